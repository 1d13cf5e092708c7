//! `pmsmctl stop`: quick stop, a ramp to zero at the configured deceleration, then disabled.

use anyhow::Result;
use pmsm_api::Action;
use std::path::Path;

/// Sends the request; the daemon answers once the loop left QuickStop.
pub fn run(socket: &Path) -> Result<()> {
    let mut client = crate::daemon::connect(socket)?;
    super::apply(
        &mut client,
        Action::QuickStop,
        "quick stop: ramped to zero, drive disabled",
    )?;
    Ok(())
}
