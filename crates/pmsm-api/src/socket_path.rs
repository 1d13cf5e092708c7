//! Where the daemon listens unless told otherwise.

use std::path::PathBuf;

/// The control socket's default path, the same for `pmsmd` and its
/// clients: `$PMSMD_SOCKET` if set; else `/run/pmsmd/pmsmd.sock` if
/// `/run/pmsmd` exists (the systemd unit's runtime directory); else
/// `$XDG_RUNTIME_DIR/pmsmd.sock`; else `/tmp/pmsmd-<uid>.sock`.
pub fn default_socket_path() -> PathBuf {
    if let Some(p) = std::env::var_os("PMSMD_SOCKET").filter(|p| !p.is_empty()) {
        return PathBuf::from(p);
    }
    let system = PathBuf::from("/run/pmsmd");
    if system.is_dir() {
        return system.join("pmsmd.sock");
    }
    if let Some(dir) = std::env::var_os("XDG_RUNTIME_DIR").filter(|p| !p.is_empty()) {
        return PathBuf::from(dir).join("pmsmd.sock");
    }
    // SAFETY: getuid has no preconditions and cannot fail.
    let uid = unsafe { libc::getuid() };
    PathBuf::from(format!("/tmp/pmsmd-{uid}.sock"))
}
