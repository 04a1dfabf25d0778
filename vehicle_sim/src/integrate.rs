//! One physics step: contact planes for the step, classic RK4 with inputs held, then the
//! discrete updates (gear shifts, brake stop latches, steering limits, quaternion
//! renormalization).

use crate::dynamics::{ContactPlane, Diagnostics, Env, derivatives};
use crate::math::Vec3;
use crate::model::{Unsprung, VehicleModel, WHEELS};
use crate::state::{Continuous, VehicleState};
use crate::terrain::Terrain;
use serde::{Deserialize, Serialize};

/// How a wheel finds the ground.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum ContactMode {
    /// The terrain plane under the wheel's lowest point (exact on planes; flat and smooth
    /// ground).
    OnePoint,
    /// The envelope contact for bumps (Sui & Hirshey style): `samples` points across the disc ×
    /// `slices` across the tread; the penetrated area gives an equivalent depth, the
    /// depth-weighted terrain normals the contact normal, so a bump face tilts the force
    /// backwards.
    Envelope {
        /// Samples along the disc (≥ 3).
        samples: usize,
        /// Lateral slices across the tread width (1 or 3).
        slices: usize,
    },
}

/// Simulation settings that are not vehicle parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimConfig {
    /// Wheel–terrain contact.
    pub contact: ContactMode,
    /// Gravity, world frame [m/s²] (tilt-table tests rotate it).
    pub gravity: Vec3,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            contact: ContactMode::OnePoint,
            gravity: Vec3::new(0.0, 0.0, -crate::model::GRAVITY),
        }
    }
}

impl SimConfig {
    /// The off-road setting: envelope contact with 21 samples along the tread in each of 3
    /// lateral slices across it (a ridge narrower than the tread loads one side of the tyre).
    pub fn offroad() -> Self {
        SimConfig {
            contact: ContactMode::Envelope {
                samples: 21,
                slices: 3,
            },
            ..Self::default()
        }
    }
}

/// Hub position and spin axis (world frame) of every wheel.
pub(crate) fn wheel_frames(m: &VehicleModel, x: &Continuous) -> [(Vec3, Vec3); WHEELS] {
    let rot = x.orientation.to_matrix();
    let mut out = [(Vec3::ZERO, Vec3::Y); WHEELS];
    for body in &m.bodies {
        match body {
            Unsprung::Axle(a) => {
                let (z, phi) = (x.suspension[a.dof], x.suspension[a.dof + 1]);
                let (s, c) = phi.sin_cos();
                let r = Vec3::new(a.x, a.drop * s, a.z_rc + z - a.drop * c);
                for (j, &w) in a.wheels.iter().enumerate() {
                    let y = if j == 0 { a.half_track } else { -a.half_track };
                    let hub = r + Vec3::new(0.0, y * c, y * s);
                    out[w] = (x.position + rot.mul_vec(hub), rot.mul_vec(Vec3::new(0.0, c, s)));
                }
            }
            Unsprung::Corner(cn) => {
                let hub = Vec3::new(cn.x, cn.y, cn.z0 + x.suspension[cn.dof]);
                out[cn.wheel] = (x.position + rot.mul_vec(hub), rot.mul_vec(Vec3::Y));
            }
        }
    }
    out
}

/// The contact plane of a wheel at hub `c` with spin axis `a`.
pub(crate) fn contact_plane(
    terrain: &Terrain,
    mode: ContactMode,
    c: Vec3,
    a: Vec3,
    radius: f64,
    width: f64,
) -> ContactPlane {
    let normal_at = |x: f64, y: f64| {
        let (h, gx, gy) = terrain.height_grad(x, y);
        (h, Vec3::new(-gx, -gy, 1.0).normalized())
    };
    // One point: the lowest disc point toward the local normal, then the plane there.
    let (_, n0) = normal_at(c.x, c.y);
    let e = a * n0.dot(a) - n0;
    let e = if e.norm() > 1e-6 { e.normalized() } else { -Vec3::Z };
    let b = c + e * radius;
    let (hb, nb) = normal_at(b.x, b.y);
    let one_point = ContactPlane {
        point: Vec3::new(b.x, b.y, hb),
        normal: nb,
        mu: terrain.mu(b.x, b.y),
    };
    let ContactMode::Envelope { samples, slices } = mode else {
        return one_point;
    };
    // Envelope: vertical penetrations of the disc's lower arc, per slice.
    let forward = a.cross(Vec3::Z).normalized();
    let dx = 2.0 * radius / (samples - 1) as f64;
    let (mut area, mut nsum, mut total) = (0.0, Vec3::ZERO, 0.0);
    for l in 0..slices {
        let off = if slices == 1 {
            0.0
        } else {
            width * (l as f64 / (slices - 1) as f64 - 0.5)
        };
        for k in 0..samples {
            let xk = -radius + k as f64 * dx;
            let s = c + forward * xk + a * off;
            let bottom = c.z - (radius * radius - xk * xk).max(0.0).sqrt();
            // Heights first (cheap); the gradient only where the disc penetrates.
            let pen = terrain.height(s.x, s.y) - bottom;
            if pen > 0.0 {
                let (_, gx, gy) = terrain.height_grad(s.x, s.y);
                area += pen * dx;
                // Unnormalized normals (−∂h/∂x, −∂h/∂y, 1), depth-weighted; normalized once.
                nsum += Vec3::new(-gx, -gy, 1.0) * pen;
                total += pen;
            }
        }
    }
    if total <= 0.0 {
        return one_point;
    }
    let area = area / slices as f64;
    let n = nsum.normalized();
    // Equivalent depth of a circular segment of that area: A(d) = R² acos(1 − d/R) − (R − d)√(2Rd − d²).
    let seg = |d: f64| {
        let d = d.clamp(0.0, 2.0 * radius);
        radius * radius * (1.0 - d / radius).clamp(-1.0, 1.0).acos()
            - (radius - d) * (2.0 * radius * d - d * d).max(0.0).sqrt()
    };
    let mut d = (3.0 * area / (4.0 * (2.0 * radius).sqrt())).powf(2.0 / 3.0);
    for _ in 0..3 {
        // dA/dd = 2√(2Rd − d²), the chord length.
        let slope = 2.0 * (2.0 * radius * d - d * d).max(1e-12).sqrt();
        d = (d - (seg(d) - area) / slope).clamp(0.0, radius);
    }
    let e = a * n.dot(a) - n;
    let e = if e.norm() > 1e-6 { e.normalized() } else { -n };
    let lowest = c + e * radius;
    ContactPlane {
        point: lowest + n * d,
        normal: n,
        mu: one_point.mu,
    }
}

/// Advances `state` by one RK4 step of the model's step size with the inputs held.
pub fn physics_step(
    model: &VehicleModel,
    terrain: &Terrain,
    config: &SimConfig,
    state: &mut VehicleState,
) -> Diagnostics {
    let h = model.params.step;
    let t = &model.params.tire;
    let frames = wheel_frames(model, &state.x);
    let mut contacts = [one(); WHEELS];
    for (c, (hub, axis)) in contacts.iter_mut().zip(frames) {
        *c = contact_plane(terrain, config.contact, hub, axis, t.radius, t.width);
    }
    state.d.body_contact_active = near_ground(model, terrain, &state.x);
    let env = Env {
        terrain,
        contacts: &contacts,
        gravity: config.gravity,
        body_points: &model.body_points,
    };
    let x0 = state.x;
    let d = state.d;
    let mut diag = Diagnostics::default();
    let mut k1 = Continuous::zero_rate();
    derivatives(model, &env, &x0, &d, &mut k1, &mut diag);
    let first = diag;
    let mut xs = x0;
    xs.add_scaled(0.5 * h, &k1);
    let mut k2 = Continuous::zero_rate();
    derivatives(model, &env, &xs, &d, &mut k2, &mut diag);
    let mut xs = x0;
    xs.add_scaled(0.5 * h, &k2);
    let mut k3 = Continuous::zero_rate();
    derivatives(model, &env, &xs, &d, &mut k3, &mut diag);
    let mut xs = x0;
    xs.add_scaled(h, &k3);
    let mut k4 = Continuous::zero_rate();
    derivatives(model, &env, &xs, &d, &mut k4, &mut diag);
    let x = &mut state.x;
    x.add_scaled(h / 6.0, &k1);
    x.add_scaled(h / 3.0, &k2);
    x.add_scaled(h / 3.0, &k3);
    x.add_scaled(h / 6.0, &k4);
    x.orientation = x.orientation.normalized();
    let st = &model.params.steering;
    x.steer = x.steer.clamp(-st.max_angle, st.max_angle);
    x.brake = [x.brake[0].clamp(0.0, 1.0), x.brake[1].clamp(0.0, 1.0)];
    crate::powertrain::update_discrete(model, x, &mut state.d, &first.net_wheel_torque, h);
    state.time += h;
    first
}

fn one() -> ContactPlane {
    ContactPlane {
        point: Vec3::ZERO,
        normal: Vec3::Z,
        mu: 0.0,
    }
}

/// Whether any corner of the body box is within 5 cm of the terrain (then the body–ground
/// contact points are evaluated this step; no body point moves 5 cm in one 1 ms step).
fn near_ground(model: &VehicleModel, terrain: &Terrain, x: &Continuous) -> bool {
    let rot = x.orientation.to_matrix();
    model.body_box_corners.iter().any(|&c| {
        let w = x.position + rot.mul_vec(c);
        w.z - terrain.height(w.x, w.y) < 0.05
    })
}
