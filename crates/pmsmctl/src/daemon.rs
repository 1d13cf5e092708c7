//! Connecting to the daemon.

use anyhow::Result;
use pmsm_api::Client;
use std::path::Path;
use std::time::Duration;

/// How long a plain request waits for its reply.
pub const REPLY_TIMEOUT: Duration = Duration::from_secs(10);

/// A connection to the daemon at `socket`, replies waited for at most
/// [`REPLY_TIMEOUT`].
pub fn connect(socket: &Path) -> Result<Client> {
    Ok(Client::connect(socket, Some(REPLY_TIMEOUT))?)
}
