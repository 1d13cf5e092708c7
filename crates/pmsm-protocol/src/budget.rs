//! What the traffic of a 20 kHz loop needs from a bus, against what a bus
//! carries: frames per second each way, bits per frame, load percentage.

use core::fmt;

use crate::bits::{unstuffed_frame_bits, worst_case_frame_bits};
use crate::wire::FRAME_LEN;

/// A bus and its bit rate(s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BusKind {
    /// Classical CAN, one bit rate (1 Mbit/s at most by the standard).
    Classical {
        /// The bit rate, bit/s.
        bitrate_bps: f64,
    },
    /// CAN FD with bit-rate switching: arbitration and ACK at the nominal
    /// rate, control/data/CRC at the data rate. Our frames stay 8 bytes.
    Fd {
        /// Arbitration-phase bit rate, bit/s.
        nominal_bps: f64,
        /// Data-phase bit rate, bit/s.
        data_bps: f64,
    },
}

impl BusKind {
    /// Classical CAN at 1 Mbit/s, the standard's highest rate.
    pub const CLASSICAL_1M: BusKind = BusKind::Classical { bitrate_bps: 1e6 };
    /// CAN FD, 1 Mbit/s nominal, 5 Mbit/s data.
    pub const FD_1M_5M: BusKind = BusKind::Fd {
        nominal_bps: 1e6,
        data_bps: 5e6,
    };
    /// CAN FD, 1 Mbit/s nominal, 8 Mbit/s data.
    pub const FD_1M_8M: BusKind = BusKind::Fd {
        nominal_bps: 1e6,
        data_bps: 8e6,
    };

    /// Bits of one 8-byte frame at the nominal and at the data rate,
    /// without stuffing (`worst == false`) or with the most stuffing any
    /// payload can cause.
    pub fn frame_cost(&self, worst: bool) -> FrameCost {
        match self {
            BusKind::Classical { .. } => FrameCost {
                nominal_bits: if worst {
                    worst_case_frame_bits(FRAME_LEN)
                } else {
                    unstuffed_frame_bits(FRAME_LEN)
                },
                data_bits: 0,
            },
            BusKind::Fd { .. } => fd_frame_cost(FRAME_LEN, worst),
        }
    }

    /// Time one 8-byte frame holds the bus, IFS included.
    pub fn frame_time_s(&self, worst: bool) -> f64 {
        let cost = self.frame_cost(worst);
        match *self {
            BusKind::Classical { bitrate_bps } => cost.nominal_bits as f64 / bitrate_bps,
            BusKind::Fd {
                nominal_bps,
                data_bps,
            } => cost.nominal_bits as f64 / nominal_bps + cost.data_bits as f64 / data_bps,
        }
    }
}

impl fmt::Display for BusKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            BusKind::Classical { bitrate_bps } => {
                write!(f, "classical CAN {} kbit/s", bitrate_bps / 1e3)
            }
            BusKind::Fd {
                nominal_bps,
                data_bps,
            } => write!(
                f,
                "CAN FD {} kbit/s / {} kbit/s data",
                nominal_bps / 1e3,
                data_bps / 1e3
            ),
        }
    }
}

/// Bits of one frame by the rate they are sent at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameCost {
    /// Bits sent at the nominal (arbitration) rate.
    pub nominal_bits: u32,
    /// Bits sent at the data rate (0 for classical CAN).
    pub data_bits: u32,
}

impl FrameCost {
    /// All bits of the frame, both rates.
    pub const fn total_bits(&self) -> u32 {
        self.nominal_bits + self.data_bits
    }
}

/// ISO 11898-1 CAN FD base format, BRS set, payload <= 16 bytes (CRC-17).
/// Nominal rate: SOF, 11-bit id, RRS, IDE, FDF, res, BRS (17) and CRC
/// delimiter, ACK, ACK delimiter, EOF, IFS (13). Data rate: ESI, DLC (5),
/// data, stuff count (4) and CRC-17 with their 6 fixed stuff bits. Dynamic
/// stuffing covers SOF..data; the worst case puts at most 4 of its bits in
/// the 17-bit arbitration phase, the rest at the data rate. The rate switches
/// inside BRS and the CRC delimiter; counting both at the nominal rate
/// overstates the time by under one nominal bit.
fn fd_frame_cost(len: u8, worst: bool) -> FrameCost {
    let data = 8 * u32::from(len.min(16));
    let arbitration = 17;
    let control = 5;
    let crc_field = 4 + 17 + 6;
    let (arbitration_stuff, data_stuff) = if worst {
        let total = (arbitration + control + data - 1) / 4;
        let in_arbitration = (arbitration - 1) / 4;
        (in_arbitration, total - in_arbitration)
    } else {
        (0, 0)
    };
    FrameCost {
        nominal_bits: arbitration + arbitration_stuff + 13,
        data_bits: control + data + data_stuff + crc_field,
    }
}

/// The frames a control loop puts on the bus. Every frame is 8 bytes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrafficPlan {
    /// Drives sharing the bus, each with its own Command/Feedback stream.
    pub drives: u32,
    /// Command and Feedback rate per drive (the loop rate).
    pub loop_rate_hz: f64,
    /// DriveStatus rate per drive.
    pub status_rate_hz: f64,
    /// Heartbeat rate per node (the controller and every drive).
    pub heartbeat_rate_hz: f64,
    /// LoadFeedback rate per load stand (one stand per drive).
    pub load_feedback_rate_hz: f64,
    /// LoadCommand rate per load stand (sent on change: an upper bound).
    pub load_command_rate_hz: f64,
}

impl Default for TrafficPlan {
    /// One drive at 20 kHz, status every 20 ms, heartbeats every 100 ms, load
    /// feedback every 1 ms, at most 10 load commands per second.
    fn default() -> TrafficPlan {
        TrafficPlan {
            drives: 1,
            loop_rate_hz: pmsm_core::SAMPLE_RATE_HZ,
            status_rate_hz: 50.0,
            heartbeat_rate_hz: 10.0,
            load_feedback_rate_hz: 1000.0,
            load_command_rate_hz: 10.0,
        }
    }
}

impl TrafficPlan {
    /// Frames per second the controller sends: Commands, LoadCommands, its
    /// heartbeat.
    pub fn controller_tx_frames_per_s(&self) -> f64 {
        let drives = f64::from(self.drives);
        drives * (self.loop_rate_hz + self.load_command_rate_hz) + self.heartbeat_rate_hz
    }

    /// Frames per second the controller receives: Feedback, DriveStatus,
    /// heartbeats of the drives, LoadFeedback.
    pub fn controller_rx_frames_per_s(&self) -> f64 {
        f64::from(self.drives)
            * (self.loop_rate_hz
                + self.status_rate_hz
                + self.heartbeat_rate_hz
                + self.load_feedback_rate_hz)
    }

    /// Frames per second that do not scale with the loop rate.
    fn slow_frames_per_s(&self) -> f64 {
        self.controller_tx_frames_per_s() + self.controller_rx_frames_per_s()
            - 2.0 * f64::from(self.drives) * self.loop_rate_hz
    }
}

/// The plan's traffic against one bus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BusBudget {
    /// The bus the budget is for.
    pub bus: BusKind,
    /// The traffic it is for.
    pub plan: TrafficPlan,
    /// Frames per second the controller sends.
    pub controller_tx_frames_per_s: f64,
    /// Frames per second the controller receives.
    pub controller_rx_frames_per_s: f64,
    /// Bits of one 8-byte frame, no stuffing (all rates added).
    pub frame_bits_best: u32,
    /// Bits of one 8-byte frame, worst-case stuffing.
    pub frame_bits_worst: u32,
    /// Time of one frame on the wire, no stuffing, s.
    pub frame_time_best_s: f64,
    /// Time of one frame on the wire, worst-case stuffing, s.
    pub frame_time_worst_s: f64,
    /// Bits per second the traffic needs (worst-case stuffing, all rates added).
    pub bits_per_s_worst: f64,
    /// Share of the bus's time the traffic needs, percent.
    pub load_percent_best: f64,
    /// Share of the bus's time the traffic needs with worst-case stuffing, percent.
    pub load_percent_worst: f64,
    /// Command then Feedback back to back, worst case: the least wire time
    /// of one period's round trip, with an idle bus.
    pub round_trip_wire_time_s: f64,
    /// The highest loop rate this bus carries with the plan's slow traffic
    /// (worst-case stuffing, 100 % load, no margin).
    pub max_loop_rate_hz: f64,
}

impl BusBudget {
    /// The budget of `plan` on `bus`.
    pub fn compute(bus: BusKind, plan: &TrafficPlan) -> BusBudget {
        let tx = plan.controller_tx_frames_per_s();
        let rx = plan.controller_rx_frames_per_s();
        let frames_per_s = tx + rx;
        let best = bus.frame_time_s(false);
        let worst = bus.frame_time_s(true);
        let frame_bits_worst = bus.frame_cost(true).total_bits();
        let periodic_frames_per_loop = 2.0 * f64::from(plan.drives);
        let spare = 1.0 - plan.slow_frames_per_s() * worst;
        let max_loop_rate_hz = if spare <= 0.0 || periodic_frames_per_loop == 0.0 {
            0.0
        } else {
            spare / (periodic_frames_per_loop * worst)
        };
        BusBudget {
            bus,
            plan: *plan,
            controller_tx_frames_per_s: tx,
            controller_rx_frames_per_s: rx,
            frame_bits_best: bus.frame_cost(false).total_bits(),
            frame_bits_worst,
            frame_time_best_s: best,
            frame_time_worst_s: worst,
            bits_per_s_worst: frames_per_s * f64::from(frame_bits_worst),
            load_percent_best: 100.0 * frames_per_s * best,
            load_percent_worst: 100.0 * frames_per_s * worst,
            round_trip_wire_time_s: 2.0 * worst,
            max_loop_rate_hz,
        }
    }

    /// The traffic fits even with worst-case stuffing.
    pub fn fits(&self) -> bool {
        self.load_percent_worst <= 100.0
    }

    /// A markdown table of budgets, one row each (used by `docs/protocol.md`).
    pub fn write_markdown_table(out: &mut impl fmt::Write, budgets: &[BusBudget]) -> fmt::Result {
        writeln!(
            out,
            "| bus | ctrl -> drive frames/s | drive -> ctrl frames/s | bits/frame (no stuffing .. worst) | frame time us (best .. worst) | needs kbit/s (worst) | load % (best .. worst) | Command+Feedback wire time us | max loop rate Hz |"
        )?;
        writeln!(out, "|---|---|---|---|---|---|---|---|---|")?;
        for b in budgets {
            writeln!(
                out,
                "| {} | {:.0} | {:.0} | {} .. {} | {:.2} .. {:.2} | {:.0} | {:.1} .. {:.1} | {:.2} | {:.0} |",
                b.bus,
                b.controller_tx_frames_per_s,
                b.controller_rx_frames_per_s,
                b.frame_bits_best,
                b.frame_bits_worst,
                b.frame_time_best_s * 1e6,
                b.frame_time_worst_s * 1e6,
                b.bits_per_s_worst / 1e3,
                b.load_percent_best,
                b.load_percent_worst,
                b.round_trip_wire_time_s * 1e6,
                b.max_loop_rate_hz,
            )?;
        }
        Ok(())
    }
}

impl fmt::Display for BusBudget {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: {} drive(s) at {:.0} Hz need {:.0} frames/s controller->drives and {:.0} frames/s drives->controller, {}..{} bits/frame, load {:.1} %..{:.1} %",
            self.bus,
            self.plan.drives,
            self.plan.loop_rate_hz,
            self.controller_tx_frames_per_s,
            self.controller_rx_frames_per_s,
            self.frame_bits_best,
            self.frame_bits_worst,
            self.load_percent_best,
            self.load_percent_worst,
        )?;
        if !self.fits() {
            write!(
                f,
                " -- OVER 100 %: this bus carries this loop up to {:.0} Hz",
                self.max_loop_rate_hz
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classical_1m_cannot_carry_20_khz() {
        let b = BusBudget::compute(BusKind::CLASSICAL_1M, &TrafficPlan::default());
        assert_eq!((b.frame_bits_best, b.frame_bits_worst), (111, 135));
        assert!(!b.fits());
        // 2 x 20 kHz x 135 bits alone is 540 % of 1 Mbit/s.
        assert!(b.load_percent_worst > 540.0);
        assert!(b.max_loop_rate_hz > 3000.0 && b.max_loop_rate_hz < 3700.0);
        // The loop rate that max_loop_rate_hz names fills the bus exactly.
        let at_max = TrafficPlan {
            loop_rate_hz: b.max_loop_rate_hz,
            ..TrafficPlan::default()
        };
        let full = BusBudget::compute(BusKind::CLASSICAL_1M, &at_max);
        assert!((full.load_percent_worst - 100.0).abs() < 1e-9);
    }

    #[test]
    fn fd_frame_bits() {
        // 8 bytes: nominal 17 + 13, data 5 + 64 + 27; worst stuffing
        // (86 - 1) / 4 = 21 bits, 4 of them in arbitration.
        assert_eq!(
            BusKind::FD_1M_5M.frame_cost(false),
            FrameCost {
                nominal_bits: 30,
                data_bits: 96
            }
        );
        assert_eq!(
            BusKind::FD_1M_8M.frame_cost(true),
            FrameCost {
                nominal_bits: 34,
                data_bits: 113
            }
        );
        let t = BusKind::FD_1M_8M.frame_time_s(true);
        assert!((t - (34e-6 + 113.0 / 8e6)).abs() < 1e-15);
    }
}
