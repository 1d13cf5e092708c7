//! proptest strategies for every message, shared by the test files.
#![allow(dead_code)]

use pmsm_core::VoltageVector;
use pmsm_protocol::{
    Command, DriveState, DriveStatus, FaultFlags, Feedback, Frame, Heartbeat, LoadCommand,
    LoadFeedback, LoadInstant, LoadState, NodeId, NodeState,
};
use proptest::prelude::*;

pub fn vector() -> impl Strategy<Value = VoltageVector> {
    (0u8..=7).prop_map(|i| VoltageVector::from_index(i).unwrap())
}

pub fn node() -> impl Strategy<Value = NodeId> {
    (0u8..=NodeId::MAX).prop_map(|n| NodeId::new(n).unwrap())
}

pub fn command() -> impl Strategy<Value = Command> {
    (vector(), any::<bool>(), any::<u8>()).prop_map(|(v, e, s)| Command::new(v, e, s))
}

pub fn feedback() -> impl Strategy<Value = Feedback> {
    (
        any::<i16>(),
        any::<i16>(),
        0u32..(1 << 17),
        vector(),
        any::<bool>(),
        any::<bool>(),
        any::<u8>(),
    )
        .prop_map(
            |(i_a_raw, i_b_raw, angle_counts, v, enabled, fault, sequence)| Feedback {
                i_a_raw,
                i_b_raw,
                angle_counts,
                latched_vector: v,
                enabled,
                fault,
                sequence,
            },
        )
}

pub fn drive_status() -> impl Strategy<Value = DriveStatus> {
    (
        any::<u16>(),
        0u8..=FaultFlags::ALL.bits(),
        any::<bool>(),
        any::<u8>(),
        any::<u8>(),
        any::<u8>(),
    )
        .prop_map(
            |(dc_bus_raw, faults, enabled, watchdog_trips, bad_frames, sequence)| DriveStatus {
                dc_bus_raw,
                faults: FaultFlags::from_bits(faults).unwrap(),
                state: if enabled {
                    DriveState::Enabled
                } else {
                    DriveState::Safe
                },
                watchdog_trips,
                bad_frames,
                sequence,
            },
        )
}

pub fn load_command() -> impl Strategy<Value = LoadCommand> {
    (
        any::<i16>(),
        any::<u16>(),
        any::<bool>(),
        any::<u8>(),
        0..=LoadInstant::MAX_RAW,
    )
        .prop_map(
            |(torque_target_raw, rise_time_ms, enable, sequence, instant)| LoadCommand {
                torque_target_raw,
                rise_time_ms,
                enable,
                sequence,
                instant: LoadInstant::from_raw(instant).expect("in range by construction"),
            },
        )
}

pub fn load_state() -> impl Strategy<Value = LoadState> {
    (0u8..=3).prop_map(|c| LoadState::from_code(c).unwrap())
}

pub fn load_feedback() -> impl Strategy<Value = LoadFeedback> {
    (any::<i16>(), any::<i16>(), load_state(), any::<u8>()).prop_map(
        |(torque_measured_raw, torque_target_raw, state, sequence)| LoadFeedback {
            torque_measured_raw,
            torque_target_raw,
            state,
            sequence,
        },
    )
}

pub fn node_state() -> impl Strategy<Value = NodeState> {
    prop_oneof![
        Just(NodeState::BootUp),
        Just(NodeState::Stopped),
        Just(NodeState::Operational),
        Just(NodeState::PreOperational),
    ]
}

pub fn heartbeat() -> impl Strategy<Value = Heartbeat> {
    (
        node_state(),
        any::<u16>(),
        any::<u16>(),
        0u8..=FaultFlags::ALL.bits(),
    )
        .prop_map(|(state, counter, run_id, f)| Heartbeat {
            state,
            counter,
            run_id,
            faults: FaultFlags::from_bits(f).unwrap_or(FaultFlags::NONE),
        })
}

pub fn frame() -> impl Strategy<Value = Frame> {
    prop_oneof![
        command().prop_map(Frame::Command),
        feedback().prop_map(Frame::Feedback),
        load_command().prop_map(Frame::LoadCommand),
        load_feedback().prop_map(Frame::LoadFeedback),
        drive_status().prop_map(Frame::DriveStatus),
        heartbeat().prop_map(Frame::Heartbeat),
    ]
}
