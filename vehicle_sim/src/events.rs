//! Events: rollover, collisions, leaving the field or track, wheel lift, airborne, belly
//! contact, stuck, and completed laps.

use crate::dynamics::Diagnostics;
use crate::math::Vec3;
use crate::model::VehicleModel;
use crate::obstacles::{ObstacleKind, circle_hits_rectangle};
use crate::state::VehicleState;
use crate::world::{LapCounter, World};
use serde::{Deserialize, Serialize};

/// Something that happened during a control period.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Event {
    /// Tilt beyond 45° (not terminal).
    RolloverWarning,
    /// Tilt beyond 70°, or a roof or side point touched the ground (terminal).
    Rollover,
    /// The body hit an obstacle (terminal).
    Collision(ObstacleKind),
    /// A footprint corner left the field or the track (terminal).
    OutOfBounds,
    /// Lateral load transfer ratio ≥ 0.99 for more than 0.1 s: the wheels of one side lifted.
    WheelLift,
    /// No wheel touches the ground.
    Airborne,
    /// The underside touched the ground (high-centering).
    BellyContact,
    /// Slower than 0.2 m/s for 5 s despite throttle above 0.5 (terminal).
    Stuck,
    /// A lap of the track was completed, with its time [s].
    LapCompleted {
        /// Laps so far.
        lap: usize,
        /// Time of this lap [s].
        time: f64,
    },
}

impl Event {
    /// Whether the episode must end.
    pub fn is_terminal(&self) -> bool {
        matches!(
            self,
            Event::Rollover | Event::Collision(_) | Event::OutOfBounds | Event::Stuck
        )
    }
}

/// Tilt of the body: the angle between body z and world z [rad].
pub fn tilt(state: &VehicleState) -> f64 {
    let z = state.x.orientation.to_matrix().col(2);
    z.z.clamp(-1.0, 1.0).acos()
}

/// Stateful detection (timers, latches, the lap counter).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EventDetector {
    lift_time: f64,
    slow_time: f64,
    warned: bool,
    lifted: bool,
    /// Laps on tracks.
    pub laps: LapCounter,
}

impl EventDetector {
    /// A detector for a run starting in `state`.
    pub fn new(world: &World, state: &VehicleState) -> Self {
        let mut laps = LapCounter::default();
        if let Some(line) = world.centreline.as_ref().filter(|l| l.closed) {
            let p = state.x.position;
            let (s, _) = line.project(p.x, p.y);
            laps.update(line, s, state.time);
        }
        EventDetector {
            lift_time: 0.0,
            slow_time: 0.0,
            warned: false,
            lifted: false,
            laps,
        }
    }

    /// Events after a control period of length `period`.
    pub fn update(
        &mut self,
        model: &VehicleModel,
        world: &World,
        state: &VehicleState,
        diag: &Diagnostics,
        period: f64,
    ) -> Vec<Event> {
        let mut events = Vec::new();
        let t = tilt(state);
        if t > 70f64.to_radians() || diag.roof_contact {
            events.push(Event::Rollover);
        } else if t > 45f64.to_radians() && !self.warned {
            self.warned = true;
            events.push(Event::RolloverWarning);
        }
        // Footprint in the ground plane.
        let g = &model.params.geometry;
        let rot = state.x.orientation.to_matrix();
        let p = state.x.position;
        let front = g.sprung_cg_to_front + g.front_overhang;
        let centre_x = front - 0.5 * g.body_length;
        let centre = p + rot.mul_vec(Vec3::new(centre_x, 0.0, 0.0));
        let (_, _, yaw) = state.x.orientation.to_euler();
        let (hl, hw) = (0.5 * g.body_length, 0.5 * g.body_width);
        let corners = [(hl, hw), (hl, -hw), (-hl, hw), (-hl, -hw)]
            .map(|(a, b)| centre + rot.mul_vec(Vec3::new(a, b, 0.0)));
        if corners.iter().any(|c| !world.inside(c.x, c.y)) {
            events.push(Event::OutOfBounds);
        }
        // Obstacles: circle vs rectangle, and the obstacle must reach above the body's underside.
        let bottom = p.z - g.sprung_cg_height + g.ground_clearance;
        let reach = hl.hypot(hw);
        let mut hit = None;
        world.obstacles.near(centre.x, centre.y, reach + 2.0, |c| {
            let top = world.terrain.height(c.x, c.y) + c.height;
            if hit.is_none()
                && top > bottom
                && circle_hits_rectangle((c.x, c.y), c.radius, (centre.x, centre.y), yaw, hl, hw)
            {
                hit = Some(c.kind);
            }
        });
        if let Some(kind) = hit {
            events.push(Event::Collision(kind));
        }
        let fz = diag.wheel_load;
        let total: f64 = fz.iter().sum();
        if total <= 0.0 {
            events.push(Event::Airborne);
        } else {
            let ltr = ((fz[0] + fz[2]) - (fz[1] + fz[3])).abs() / total;
            if ltr >= 0.99 {
                self.lift_time += period;
            } else {
                self.lift_time = 0.0;
                self.lifted = false;
            }
            if self.lift_time > 0.1 && !self.lifted {
                self.lifted = true;
                events.push(Event::WheelLift);
            }
        }
        if diag.body_contact_force > 0.0 && !diag.roof_contact {
            events.push(Event::BellyContact);
        }
        if state.x.velocity.norm() < 0.2 && state.d.throttle > 0.5 {
            self.slow_time += period;
            if self.slow_time > 5.0 {
                events.push(Event::Stuck);
            }
        } else {
            self.slow_time = 0.0;
        }
        if let Some(line) = world.centreline.as_ref().filter(|l| l.closed) {
            let (s, _) = line.project(p.x, p.y);
            if let Some(time) = self.laps.update(line, s, state.time) {
                events.push(Event::LapCompleted {
                    lap: self.laps.laps,
                    time,
                });
            }
        }
        events
    }
}
