//! `--can IFACE`: a drive on SocketCAN, free-running. The interface's bit
//! rate is the one the opened bus read over netlink (`CanBus::medium`); a
//! loop whose traffic the bus cannot carry is refused (with the budget in
//! the message) unless `allow_overload`. vcan has no bit rate: allowed.

use crate::config::Config;
use crate::error::DaemonError;
use pmsm_bus::{BusMedium, CanBus, SocketCanBus};
use pmsm_protocol::{BusBudget, BusKind, NodeId, TrafficPlan};
use pmsm_rt::controller_filters;

/// An opened interface.
pub struct OpenedCan {
    /// The loop's socket.
    pub bus: SocketCanBus,
    /// Its name.
    pub interface: String,
    /// Worst-case load of the loop's traffic, percent (None: no bit rate).
    pub load_percent: Option<f64>,
}

/// The budget of the loop's traffic at `bitrate_bps`.
pub fn budget(bitrate_bps: u32) -> BusBudget {
    BusBudget::compute(
        BusKind::Classical {
            bitrate_bps: f64::from(bitrate_bps),
        },
        &TrafficPlan {
            loop_rate_hz: 1.0 / pmsm_core::SAMPLE_PERIOD_S,
            ..TrafficPlan::default()
        },
    )
}

/// Whether a bus of `bitrate_bps` (None: no bit rate) may carry the loop.
pub fn check_budget(
    interface: &str,
    bitrate_bps: Option<u32>,
    allow_overload: bool,
) -> Result<Option<f64>, DaemonError> {
    let Some(bps) = bitrate_bps else {
        tracing::info!("{interface} has no bit rate (vcan): no bus budget to check");
        return Ok(None);
    };
    let b = budget(bps);
    if b.fits() {
        tracing::info!("{interface} at {bps} bit/s: {b}");
    } else if allow_overload {
        tracing::warn!("{interface} at {bps} bit/s cannot carry the loop: {b}; starting anyway (allow_overload)");
    } else {
        return Err(DaemonError::Drive(format!(
            "{interface} at {bps} bit/s cannot carry the loop: {b} (pass --allow-overload to start anyway)"
        )));
    }
    Ok(Some(b.load_percent_worst))
}

/// The bit rate of the opened interface (None: it has none, as vcan); an
/// interface whose bit rate netlink would not give is refused.
fn bitrate(interface: &str, medium: BusMedium) -> Result<Option<u32>, DaemonError> {
    match medium {
        BusMedium::SocketCanUnreadable => Err(DaemonError::Drive(format!(
            "{interface}: cannot read its bit rate over netlink"
        ))),
        m => Ok(m.bitrate_bps().filter(|&b| b > 0)),
    }
}

/// Opens the configured interface and checks its budget (the socket is
/// closed again if the bus cannot carry the loop).
pub fn open(config: &Config) -> Result<OpenedCan, DaemonError> {
    let interface = config.drive.interface.clone().ok_or_else(|| {
        DaemonError::Config("config key drive.interface: mode \"can\" needs an interface".into())
    })?;
    let node = NodeId::new(config.drive.node).map_err(|_| {
        DaemonError::Config(format!(
            "config key drive.node: {} is not 1..=15",
            config.drive.node
        ))
    })?;
    let bus = SocketCanBus::open(&interface, &controller_filters(node))
        .map_err(|e| DaemonError::Drive(format!("{interface}: {e}")))?;
    let load_percent = check_budget(
        &interface,
        bitrate(&interface, bus.medium())?,
        config.drive.allow_overload,
    )?;
    Ok(OpenedCan {
        bus,
        interface,
        load_percent,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_slow_bus_is_refused_with_its_budget_unless_allowed() {
        let e = check_budget("can0", Some(125_000), false).unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("cannot carry") && text.contains("allow-overload"),
            "{text}"
        );
        assert!(check_budget("can0", Some(125_000), true).unwrap().is_some());
        assert_eq!(check_budget("vcan0", None, false).unwrap(), None);
    }

    #[test]
    fn the_bit_rate_comes_from_the_medium_and_an_unreadable_one_is_refused() {
        let can = BusMedium::SocketCan {
            bitrate_bps: Some(500_000),
        };
        assert_eq!(bitrate("can0", can).unwrap(), Some(500_000));
        let vcan = BusMedium::SocketCan { bitrate_bps: None };
        assert_eq!(bitrate("vcan0", vcan).unwrap(), None);
        let zero = BusMedium::SocketCan {
            bitrate_bps: Some(0),
        };
        assert_eq!(bitrate("can0", zero).unwrap(), None);
        let e = bitrate("can0", BusMedium::SocketCanUnreadable).unwrap_err();
        assert!(e.to_string().contains("netlink"), "{e}");
    }
}
