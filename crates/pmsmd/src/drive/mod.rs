//! Where the drive is: the embedded emulator ([`sim`]) or SocketCAN
//! ([`can`]). Either way the loop gets one bus endpoint, wrapped in
//! [`counting::CountingBus`] so the status can report live bus counters.

pub mod can;
pub mod counting;
pub mod sim;

use crate::config::{Config, DriveMode};
use crate::error::DaemonError;
use counting::{BusCounters, CountingBus};
use pmsm_bus::CanBus;
use std::sync::Arc;

/// The loop's side of the drive, and what status says about it.
pub struct Drive {
    /// The loop's bus endpoint.
    pub bus: CountingBus<Box<dyn CanBus>>,
    /// Live counters of that endpoint.
    pub counters: Arc<BusCounters>,
    /// Interface name, `in-process` for the embedded drive.
    pub interface: String,
    /// Worst-case load of the loop's traffic at the interface's bit rate,
    /// percent (`None`: no bit rate).
    pub load_percent: Option<f64>,
    /// The embedded drive, stopped at shutdown.
    pub sim: Option<sim::SimDrive>,
}

impl Drive {
    /// Opens the drive the configuration names.
    pub fn open(config: &Config) -> Result<Drive, DaemonError> {
        let (bus, interface, load_percent, sim): (Box<dyn CanBus>, _, _, _) =
            match config.drive.mode {
                DriveMode::Sim => {
                    let (endpoint, sim) = sim::SimDrive::start(config)?;
                    (endpoint, "in-process".to_string(), None, Some(sim))
                }
                DriveMode::Can => {
                    let opened = can::open(config)?;
                    (
                        Box::new(opened.bus),
                        opened.interface,
                        opened.load_percent,
                        None,
                    )
                }
            };
        let counters = Arc::new(BusCounters::default());
        Ok(Drive {
            bus: CountingBus::new(bus, Arc::clone(&counters)),
            counters,
            interface,
            load_percent,
            sim,
        })
    }
}
