//! Direct force feedback: the master renders the (delayed) measured slave force, `F_m[k] = F_s[k]`;
//! the slave follows the (delayed) master position. The baseline every other pipeline is compared
//! with: transparent without delay, unstable against stiff contact with enough of it.

use crate::SlaveCommand;
use crate::channel::Message;
use crate::frame::FrameMap;
use crate::render::{MasterContext, MasterHalf, SlaveContext, SlaveHalf, post};
use crate::units::Vec3;

/// The master half of direct force feedback.
#[derive(Debug, Clone)]
pub struct DirectMaster {
    map: FrameMap,
    feedback: Vec3,
}

impl DirectMaster {
    /// With the map from master workspace to slave workspace.
    pub fn new(map: FrameMap) -> Self {
        DirectMaster {
            map,
            feedback: Vec3::ZERO,
        }
    }
}

impl MasterHalf for DirectMaster {
    fn tick(&mut self, ctx: &mut MasterContext<'_>) {
        for m in ctx.inbox {
            if let Message::SlaveState { force, .. } = m {
                self.feedback = self.map.force_to_master(*force);
            }
        }
        ctx.force = self.feedback;
        post(
            ctx.outbox,
            Message::MasterState {
                t: ctx.t,
                position: ctx.master.position,
                velocity: ctx.master.velocity,
            },
        );
    }
}

/// The slave half of direct force feedback.
#[derive(Debug, Clone)]
pub struct DirectSlave {
    map: FrameMap,
    target: Option<(Vec3, Vec3)>,
}

impl DirectSlave {
    /// With the map from master workspace to slave workspace.
    pub fn new(map: FrameMap) -> Self {
        DirectSlave { map, target: None }
    }
}

impl SlaveHalf for DirectSlave {
    fn tick(&mut self, ctx: &mut SlaveContext<'_>) {
        for m in ctx.inbox {
            if let Message::MasterState {
                position, velocity, ..
            } = m
            {
                self.target = Some((
                    self.map.position_to_slave(*position),
                    self.map.velocity_to_slave(*velocity),
                ));
            }
        }
        ctx.command = match self.target {
            Some((position, velocity)) => SlaveCommand::Position { position, velocity },
            None => SlaveCommand::Hold,
        };
        post(
            ctx.outbox,
            Message::SlaveState {
                t: ctx.t,
                position: ctx.slave.position,
                velocity: ctx.slave.velocity,
                force: ctx.slave.contact_force,
            },
        );
    }
}
