//! `--can IFACE`: a drive on SocketCAN, free-running. The interface's bit
//! rate is read over netlink; a loop whose traffic the bus cannot carry is
//! refused (with the budget in the message) unless `allow_overload`. vcan
//! has no bit rate: allowed.

use crate::config::Config;
use crate::error::DaemonError;
use pmsm_bus::SocketCanBus;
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

/// The interface's bit rate from netlink (None: it has none, as vcan).
fn bitrate(interface: &str) -> Result<Option<u32>, DaemonError> {
    let iface = socketcan::CanInterface::open(interface).map_err(|e| {
        DaemonError::Drive(format!("{interface}: cannot query it over netlink: {e}"))
    })?;
    match iface.bit_rate() {
        Ok(r) => Ok(r.filter(|&b| b > 0)),
        Err(e) => Err(DaemonError::Drive(format!(
            "{interface}: cannot read its bit rate over netlink: {e}"
        ))),
    }
}

/// Opens the configured interface after checking its budget.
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
    let load_percent = check_budget(
        &interface,
        bitrate(&interface)?,
        config.drive.allow_overload,
    )?;
    let bus = SocketCanBus::open(&interface, &controller_filters(node))
        .map_err(|e| DaemonError::Drive(format!("{interface}: {e}")))?;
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
}
