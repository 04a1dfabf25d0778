//! The immutable vehicle model: parameters turned into the geometry, masses and preloads the
//! equations of motion use, including the static design position (level body, every body in
//! equilibrium on flat ground at rest).

use crate::SimError;
use crate::math::Vec3;
use crate::params::{Drive, Powertrain, SuspensionKind, VehicleParams};

/// Standard gravity [m/s²].
pub const GRAVITY: f64 = 9.81;

/// Wheel order everywhere: front-left, front-right, rear-left, rear-right.
pub const WHEELS: usize = 4;

/// An unsprung body: a beam axle (heave and roll about its roll centre) or one corner (travel
/// along the body's vertical).
#[derive(Clone, Debug)]
pub(crate) enum Unsprung {
    Axle(Axle),
    Corner(Corner),
}

/// A beam axle. Chassis-frame geometry at the design position (origin at the sprung CG):
/// roll centre at (x, 0, z_rc); the axle CG lies `drop` below the roll centre along the axle's
/// own z; the hubs are ±half_track along its y; the springs ±spring_half along its y.
#[derive(Clone, Debug)]
pub(crate) struct Axle {
    pub x: f64,
    pub z_rc: f64,
    pub drop: f64,
    pub half_track: f64,
    pub spring_half: f64,
    pub mass: f64,
    /// Principal inertia about the axle CG in the axle frame (roll, pitch, yaw).
    pub inertia: Vec3,
    pub spring: f64,
    pub damper: f64,
    /// Static spring compression c₀ per side.
    pub preload: f64,
    pub anti_roll: f64,
    /// Index of the heave DOF in the suspension state (roll is the next one).
    pub dof: usize,
    /// Wheel indices (left, right).
    pub wheels: [usize; 2],
    pub steered: bool,
}

/// An independent corner: CG and hub at (x, y, z0 + s) in the chassis frame.
#[derive(Clone, Debug)]
pub(crate) struct Corner {
    pub x: f64,
    pub y: f64,
    pub z0: f64,
    pub mass: f64,
    pub spring: f64,
    pub damper: f64,
    pub preload: f64,
    /// Camber [rad] per metre of travel, signed so positive travel tilts the wheel top inward.
    pub camber_gain: f64,
    pub dof: usize,
    pub wheel: usize,
    pub steered: bool,
}

/// Parameters plus everything derived from them, shared (read-only) by every state.
#[derive(Clone, Debug)]
pub struct VehicleModel {
    /// The parameters.
    pub params: VehicleParams,
    pub(crate) bodies: Vec<Unsprung>,
    pub(crate) total_mass: f64,
    /// Static load of each wheel on flat ground [N].
    pub(crate) static_load: [f64; WHEELS],
    /// Which wheels are driven.
    pub(crate) driven: [bool; WHEELS],
    /// Stop stiffness per unit spring rate and its ramp.
    pub(crate) stop_factor: f64,
    pub(crate) stop_ramp: f64,
    pub(crate) travel: f64,
    /// Body sample points (chassis frame) for body–ground contact; `true` for roof and side
    /// points (their contact means rollover).
    pub(crate) body_points: Vec<(Vec3, bool)>,
    /// The eight corners of the body box (chassis frame).
    pub(crate) body_box_corners: [Vec3; 8],
}

impl VehicleModel {
    /// Builds the model from validated parameters.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] if the parameters do not validate.
    pub fn new(params: VehicleParams) -> Result<Self, SimError> {
        params.validate()?;
        let p = &params;
        let (ms, muf, mur) = (p.mass.sprung, p.mass.unsprung_front, p.mass.unsprung_rear);
        let (l, a) = (p.geometry.wheelbase, p.geometry.sprung_cg_to_front);
        let hs = p.geometry.sprung_cg_height;
        let (r0, kt) = (p.tire.radius, p.tire.vertical_stiffness);
        // Sprung load carried by each axle's springs, and each wheel's static load.
        let sprung_axle = [ms * GRAVITY * (l - a) / l, ms * GRAVITY * a / l];
        let unsprung = [muf, mur];
        let wheel_load = [
            0.5 * (sprung_axle[0] + muf * GRAVITY),
            0.5 * (sprung_axle[1] + mur * GRAVITY),
        ];
        let xs = [a, a - l];
        let tracks = [p.geometry.track_front, p.geometry.track_rear];
        let springs = [p.suspension.spring_front, p.suspension.spring_rear];
        let dampers = [p.suspension.damper_front, p.suspension.damper_rear];
        let rcs = [p.suspension.roll_center_front, p.suspension.roll_center_rear];
        let arbs = [p.suspension.anti_roll_front, p.suspension.anti_roll_rear];
        let roll_inertia = [p.mass.axle_roll_inertia_front, p.mass.axle_roll_inertia_rear];
        let mut bodies = Vec::new();
        for e in 0..2 {
            // Hub height at rest: the tyre is compressed by its static load.
            let hub = r0 - wheel_load[e] / kt;
            let preload = 0.5 * sprung_axle[e] / springs[e];
            match p.suspension.kind {
                SuspensionKind::BeamAxle => {
                    let ir = roll_inertia[e];
                    bodies.push(Unsprung::Axle(Axle {
                        x: xs[e],
                        z_rc: rcs[e] - hs,
                        drop: rcs[e] - hub,
                        half_track: 0.5 * tracks[e],
                        spring_half: 0.5 * p.suspension.spring_track,
                        mass: unsprung[e],
                        inertia: Vec3::new(ir, 0.1 * ir, ir),
                        spring: springs[e],
                        damper: dampers[e],
                        preload,
                        anti_roll: arbs[e],
                        dof: 2 * e,
                        wheels: [2 * e, 2 * e + 1],
                        steered: e == 0,
                    }));
                }
                SuspensionKind::Independent => {
                    for side in 0..2 {
                        let w = 2 * e + side;
                        let y = if side == 0 {
                            0.5 * tracks[e]
                        } else {
                            -0.5 * tracks[e]
                        };
                        bodies.push(Unsprung::Corner(Corner {
                            x: xs[e],
                            y,
                            z0: hub - hs,
                            mass: 0.5 * unsprung[e],
                            spring: springs[e],
                            damper: dampers[e],
                            preload,
                            camber_gain: if side == 0 {
                                p.suspension.camber_gain
                            } else {
                                -p.suspension.camber_gain
                            },
                            dof: w,
                            wheel: w,
                            steered: e == 0,
                        }));
                    }
                }
            }
        }
        let drive = match &p.powertrain {
            Powertrain::Engine(en) => en.drive,
            Powertrain::Motor(m) => m.drive,
            Powertrain::Direct { drive, .. } => *drive,
        };
        let driven = match drive {
            Drive::Front => [true, true, false, false],
            Drive::Rear => [false, false, true, true],
            Drive::All => [true; 4],
        };
        let g = &p.geometry;
        let front = a + g.front_overhang;
        let rear = front - g.body_length;
        let (bottom, top) = (g.ground_clearance - hs, g.body_height - hs);
        let half_w = 0.5 * g.body_width;
        let mut body_points = Vec::new();
        for i in 0..3 {
            let xp = front + (rear - front) * i as f64 / 2.0;
            for j in 0..5 {
                body_points.push((
                    Vec3::new(xp, -half_w + g.body_width * j as f64 / 4.0, bottom),
                    false,
                ));
            }
            for y in [half_w, -half_w] {
                body_points.push((Vec3::new(xp, y, 0.5 * (bottom + top)), true));
                body_points.push((Vec3::new(xp, y, top), true));
            }
        }
        let mut body_box_corners = [Vec3::ZERO; 8];
        for (i, c) in body_box_corners.iter_mut().enumerate() {
            *c = Vec3::new(
                if i & 1 == 0 { front } else { rear },
                if i & 2 == 0 { half_w } else { -half_w },
                if i & 4 == 0 { bottom } else { top },
            );
        }
        Ok(VehicleModel {
            body_points,
            body_box_corners,
            total_mass: p.total_mass(),
            static_load: [wheel_load[0], wheel_load[0], wheel_load[1], wheel_load[1]],
            driven,
            stop_factor: p.suspension.stop_stiffness_factor,
            stop_ramp: p.suspension.stop_ramp,
            travel: p.suspension.travel,
            bodies,
            params,
        })
    }

    /// Total mass [kg].
    pub fn total_mass(&self) -> f64 {
        self.total_mass
    }

    /// Yaw inertia of the whole vehicle about its total CG at the design position [kg m²]: the
    /// sprung body's I_zz, its offset from the total CG, and every unsprung body's own yaw
    /// inertia and offset (in the chassis frame, origin at the sprung CG).
    pub fn yaw_inertia(&self) -> f64 {
        let ms = self.params.mass.sprung;
        let parts: Vec<(f64, f64, f64, f64)> = self
            .bodies
            .iter()
            .map(|b| match b {
                Unsprung::Axle(a) => (a.mass, a.x, 0.0, a.inertia.z),
                Unsprung::Corner(c) => (c.mass, c.x, c.y, 0.0),
            })
            .collect();
        let m = ms + parts.iter().map(|p| p.0).sum::<f64>();
        let (xc, yc) = (
            parts.iter().map(|p| p.0 * p.1).sum::<f64>() / m,
            parts.iter().map(|p| p.0 * p.2).sum::<f64>() / m,
        );
        self.params.mass.sprung_inertia[2]
            + ms * (xc * xc + yc * yc)
            + parts
                .iter()
                .map(|&(mu, x, y, iz)| iz + mu * ((x - xc).powi(2) + (y - yc).powi(2)))
                .sum::<f64>()
    }

    /// Static load of each wheel on flat ground [N] (FL, FR, RL, RR).
    pub fn static_wheel_loads(&self) -> [f64; WHEELS] {
        self.static_load
    }

    /// Static stability factor T/(2h) of the whole vehicle at rest.
    pub fn static_stability_factor(&self) -> f64 {
        let t = 0.5 * (self.params.geometry.track_front + self.params.geometry.track_rear);
        t / (2.0 * self.params.total_cg().1)
    }
}
