//! Step 5 of a cycle: the measurement the controller sends (916 bytes on the wire): the arm's
//! position, the KRL program's hold position (`cmdJntPos`) and, in command mode, the offset of
//! the reference from it (`cmdJntPosFriOffset`), so that a mirroring remote sends back exactly
//! the current reference; the interface state, quality and statistics; drive power.
//!
//! Contract: a pure function of the controller's state and the cycle's time; fields the
//! simulation does not model are zero.

use super::{SimController, TimingStatistics};
use crate::fri::{
    ControlStrategy, Header, InterfaceState, KrlData, Measurement, RobotData, RobotState, State,
    LBR_MNJ,
};

/// Drive power bits reported when powered (one per drive).
const POWER_ON_BITS: u16 = 0x7f;
/// Drive temperature reported (°C).
const TEMPERATURE: f32 = 30.0;

impl SimController {
    pub(super) fn measurement(&self, now: f64, stats: &TimingStatistics) -> Measurement {
        let mut krl = KrlData::default();
        self.config
            .krl_request
            .write_ack(&mut krl, self.state == State::Command);
        let hold = self.hold.map(|x| x as f32);
        let reference = self.segment.to;
        let offset: [f32; LBR_MNJ] = if self.state == State::Command {
            // Offset as the difference of the f32 values, so that the remote's mirror sum
            // reproduces the reference to f32 rounding.
            std::array::from_fn(|j| reference[j] as f32 - hold[j])
        } else {
            [0.0; LBR_MNJ]
        };
        let t = self.config.cycle_time as f32;
        Measurement {
            header: Header::measurement(self.send_seq, self.refl_seq),
            krl,
            intf: InterfaceState {
                timestamp: now as f32,
                state: self.state,
                quality: self.quality,
                desired_msr_sample_time: t,
                desired_cmd_sample_time: t,
                safety_limits: 0.0,
                stat: stats.to_wire(),
            },
            robot: RobotState {
                power: if self.power_on { POWER_ON_BITS } else { 0 },
                control: ControlStrategy::Position,
                error: 0,
                warning: 0,
                temperature: [TEMPERATURE; LBR_MNJ],
            },
            data: RobotData {
                msr_jnt_pos: self.servo.q.map(|x| x as f32),
                cmd_jnt_pos: hold,
                cmd_jnt_pos_fri_offset: offset,
                ..RobotData::default()
            },
        }
    }
}
