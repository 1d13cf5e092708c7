//! What a Linux network interface name may be: the one check the SocketCAN
//! backend and every command line that names an interface share.

use crate::BusError;

/// Longest Linux interface name (IFNAMSIZ less the terminating NUL).
pub const MAX_IFNAME_LEN: usize = 15;

/// Checks that `ifname` can name a Linux network interface: 1 to 15 bytes,
/// no NUL, `/`, `:` or whitespace. Whether it exists is found on opening.
///
/// ```
/// use pmsm_bus::check_interface_name;
/// assert!(check_interface_name("vcan0").is_ok());
/// assert!(check_interface_name("can/0").is_err());
/// ```
pub fn check_interface_name(ifname: &str) -> Result<(), BusError> {
    let invalid = |reason| BusError::InvalidInterfaceName {
        ifname: ifname.to_owned(),
        reason,
    };
    if ifname.is_empty() {
        return Err(invalid("empty"));
    }
    if ifname.len() > MAX_IFNAME_LEN {
        return Err(invalid("longer than 15 bytes"));
    }
    if ifname
        .bytes()
        .any(|b| b == 0 || b == b'/' || b == b':' || b.is_ascii_whitespace())
    {
        return Err(invalid("contains NUL, '/', ':' or whitespace"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_linux_accepts_and_refuses() {
        for good in ["vcan0", "can1", "a", "fifteen-bytes-x"] {
            assert!(check_interface_name(good).is_ok(), "{good}");
        }
        for bad in [
            "",
            "sixteen-bytes-xx",
            "can/0",
            "can:0",
            "can 0",
            "can\t0",
            "nul\0",
        ] {
            assert!(
                matches!(
                    check_interface_name(bad),
                    Err(BusError::InvalidInterfaceName { .. })
                ),
                "{bad:?}"
            );
        }
    }
}
