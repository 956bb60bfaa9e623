//! No robot: every command is "sent" at once and mirrored as the actual pose.

use dynreg_bcap::Hresult;
use dynreg_messages::OutputMode;

use dynreg_kinematics::denso::DensoP;

use super::{
    ActualPose, Hold, LinkCommand, LinkError, LinkReply, LinkState, Outcome, PollEvent, RobotLink,
};

/// The null link (lag runs without a robot).
#[derive(Debug, Clone)]
pub struct NullLink {
    actual: ActualPose,
    state: LinkState,
    clock: fn() -> u64,
}

impl NullLink {
    /// A null link whose robot starts at `home`.
    pub fn new(home: ActualPose) -> Self {
        Self::with_clock(home, dynreg_bb::clock::now_ns)
    }

    /// The same with a given clock for `t_sent` (tests).
    pub fn with_clock(home: ActualPose, clock: fn() -> u64) -> Self {
        Self {
            actual: home,
            state: LinkState::Idle,
            clock,
        }
    }
}

impl RobotLink for NullLink {
    fn mode(&self) -> OutputMode {
        OutputMode::Null
    }

    fn state(&self) -> LinkState {
        self.state
    }

    fn connect(&mut self, _now_ns: u64) -> Result<(), LinkError> {
        self.state = LinkState::Up;
        Ok(())
    }

    fn send(&mut self, cmd: &LinkCommand, _now_ns: u64) -> Result<Outcome, LinkError> {
        if self.state != LinkState::Up {
            return Ok(Outcome::Skipped(super::Skip::NotConnected));
        }
        let t_sent_ns = (self.clock)();
        self.actual = ActualPose {
            p: cmd.p,
            q_rad: Some(cmd.q_rad),
            t_ns: t_sent_ns,
        };
        Ok(Outcome::Sent(LinkReply {
            count: cmd.count,
            t_sent_ns,
            t_ack_ns: 0,
            hresult: Hresult::S_OK,
            actual: Some(self.actual),
        }))
    }

    fn poll(&mut self, _now_ns: u64) -> Result<PollEvent, LinkError> {
        Ok(PollEvent::Idle)
    }

    fn next_wake_ns(&self) -> Option<u64> {
        None
    }

    fn actual(&self) -> Option<ActualPose> {
        Some(self.actual)
    }

    fn read_actual(&mut self, _now_ns: u64) -> Result<Option<ActualPose>, LinkError> {
        if self.state != LinkState::Up {
            return Ok(None);
        }
        // The mirrored robot is where it was last told, now.
        self.actual.t_ns = (self.clock)();
        Ok(Some(self.actual))
    }

    fn final_hold(&mut self, p: Option<&DensoP>, _now_ns: u64) -> Result<Hold, LinkError> {
        if self.state != LinkState::Up {
            return Ok(Hold::NotConnected);
        }
        let t_sent_ns = (self.clock)();
        if let Some(p) = p {
            self.actual = ActualPose {
                p: *p,
                q_rad: if *p == self.actual.p {
                    self.actual.q_rad
                } else {
                    None
                },
                t_ns: t_sent_ns,
            };
        }
        Ok(Hold::Written(LinkReply {
            count: 0,
            t_sent_ns,
            t_ack_ns: 0,
            hresult: Hresult::S_OK,
            actual: Some(self.actual),
        }))
    }

    fn shutdown(&mut self) {
        self.state = LinkState::Idle;
    }
}
