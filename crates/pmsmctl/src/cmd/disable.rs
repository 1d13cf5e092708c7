//! `pmsmctl disable`: disable the drive, gates off.

use anyhow::Result;
use pmsm_api::Action;
use std::path::Path;

/// Sends the request and says when the loop applied it.
pub fn run(socket: &Path) -> Result<()> {
    let mut client = crate::daemon::connect(socket)?;
    super::apply(&mut client, Action::Disable, "disabled: gates off")?;
    Ok(())
}
