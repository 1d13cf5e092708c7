//! A pulled cable does not end the drive: a receive that says the interface
//! is down (ENETDOWN) is counted and waited out, and the drive serves the bus
//! again once it is back (it used to return `EmuError::Bus` and exit).

use pmsm_bus::{InProcessBus, InProcessConfig};
use pmsm_emu::{EmuConfig, EmuLimits, EmuMode, Emulator};
use std::time::Duration;

#[test]
fn the_drive_waits_for_its_interface_and_goes_on() {
    let emu = Emulator::new(EmuConfig {
        mode: EmuMode::FreeRunning,
        ..EmuConfig::default()
    })
    .unwrap();
    let bus = InProcessBus::new(InProcessConfig::default());
    let endpoint = bus.endpoint(&emu.rx_filters());
    let injector = endpoint.fault_injector();
    let handle = emu.spawn(endpoint, EmuLimits::default()).unwrap();
    std::thread::sleep(Duration::from_millis(20));
    injector.set_interface_down(true);
    std::thread::sleep(Duration::from_millis(50));
    injector.set_interface_down(false);
    std::thread::sleep(Duration::from_millis(20));
    let report = handle
        .finish()
        .expect("the drive must not end on a down interface");
    assert!(
        report.stats.interface_down_events >= 1,
        "the down interface was not counted: {:?}",
        report.stats
    );
}
