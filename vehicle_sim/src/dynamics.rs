//! The equations of motion: Kane's method in generalized speeds
//! u = [v_b, ω_b, q̇_1 … q̇_4] (sprung-mass velocity and angular velocity in its own frame, then
//! the suspension rates), giving M(q) u̇ = f(q, u) with
//!
//! * `M = Σ_k J_kᵀ diag(m_k, I_k) J_k` over the sprung mass and the unsprung bodies, where J_k
//!   maps u to body k's CG velocity and angular velocity (in closed form below: the composite
//!   rigid-body terms plus one column block per suspension DOF);
//! * `f = Σ_k J_kᵀ (F_k − m_k a_k^bias, τ_k − I_k α_k^bias − Ω_k × I_k Ω_k) + Q_susp`, where the
//!   bias accelerations collect the velocity-product terms, F_k, τ_k the applied forces (gravity,
//!   tyre forces at their material contact points through the point Jacobians, body–ground
//!   contact), and Q_susp = −∂V/∂q − ∂D/∂q̇ the springs, stops, anti-roll bars and dampers;
//!
//! solved by a Schur complement: the unsprung DOFs couple only to the sprung mass, so M reduces
//! to a 6×6 SPD system (Cholesky) plus 1×1/2×2 blocks. Large rotations are exact (quaternion
//! orientation, trigonometric axle roll); the wheels' spin is a separate DOF each (gyroscopic
//! coupling neglected, ≈0.1 % of the chassis moments).
//!
//! One evaluation (`derivatives`) runs these stages in order: the steering actuator
//! (`steering_rate`) and the road-wheel angles (`steering`); the unsprung bodies' kinematics and
//! suspension forces (`unsprung_kinematics`, with `stop_force`); the mass matrix and the
//! non-contact generalized forces (`inertia_and_body_forces`); tyre contact geometry and loads
//! (`tire_contacts`), the tyre forces and their application (`apply_tire_forces`); body–ground
//! contact (`body_contact`); the Schur-complement solve (`schur_solve`, `cholesky_solve` on the
//! 6×6 block); then the wheel spin and the actuator lags (`powertrain::wheel_dynamics`).

use crate::fastmath;
use crate::math::{Mat3, Vec3};
use crate::model::{Unsprung, VehicleModel, WHEELS};
use crate::state::{Continuous, Discrete};
use crate::terrain::Terrain;
use crate::tire::{self, TireInput};

/// Penalty stiffness [N/m] of body–ground contact points (high-centering, rollover).
const BODY_STIFFNESS: f64 = 2.0e5;
/// Their damping [N s/m] (ζ ≈ 0.5 for a few hundred kilograms per point).
const BODY_DAMPING: f64 = 1.0e4;
/// Their friction coefficient.
const BODY_FRICTION: f64 = 0.5;
/// Sliding speed [m/s] below which body–ground friction is scaled down linearly (the Coulomb
/// force's regularization through zero sliding speed).
const BODY_FRICTION_REGULARIZATION_SPEED: f64 = 0.1;
/// Rate [1/s] at which an airborne or flat-lying wheel's slips relax to zero (a 0.1 s time
/// constant).
const AIRBORNE_SLIP_DECAY_RATE: f64 = 10.0;
/// Wheel spin [rad/s] over which rolling resistance ramps up to its full value: the torque is
/// F_z r c_rr · ω/(ω₀ + |ω|) with ω₀ this value, smooth through standstill.
const ROLLING_RESISTANCE_SMOOTHING_SPIN: f64 = 0.5;
/// The effective rolling radius is r_e = r − δ/3 for a tyre deflection δ (the usual
/// approximation for a radial tyre, between the loaded radius r − δ and the free radius r).
const ROLLING_RADIUS_DEFLECTION_DIVISOR: f64 = 3.0;

/// The local contact plane of a wheel for one step: a point on the surface and the normal
/// (world frame), and the friction there.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactPlane {
    /// A point of the (effective) surface.
    pub point: Vec3,
    /// Unit normal.
    pub normal: Vec3,
    /// Road friction coefficient.
    pub mu: f64,
}

/// What the environment contributes to one evaluation.
pub(crate) struct Env<'a> {
    pub terrain: &'a Terrain,
    pub contacts: &'a [ContactPlane; WHEELS],
    pub gravity: Vec3,
    /// Body sample points in the chassis frame, and whether each is on the roof or a side.
    pub body_points: &'a [(Vec3, bool)],
}

/// Quantities of an evaluation the sensors and events need.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Diagnostics {
    /// Normal load of each tyre [N].
    pub wheel_load: [f64; WHEELS],
    /// Longitudinal and lateral tyre forces in each contact frame [N].
    pub tire_force: [(f64, f64); WHEELS],
    /// Each wheel's net torque without its brake [N m] (for the stop latch).
    pub net_wheel_torque: [f64; WHEELS],
    /// Sprung-mass acceleration v̇ (body-frame component derivative) [m/s²].
    pub velocity_rate: Vec3,
    /// Angular acceleration ω̇, body frame [rad/s²].
    pub angular_acceleration: Vec3,
    /// Total normal force of body–ground contacts [N].
    pub body_contact_force: f64,
    /// Whether a roof or side point touched the ground.
    pub roof_contact: bool,
    /// Tyre deflection of each wheel [m] (0 when airborne).
    pub tire_deflection: [f64; WHEELS],
}

/// Contact geometry of one wheel for one evaluation.
#[derive(Clone, Copy, Default)]
struct WheelGeo {
    body: usize,
    in_contact: bool,
    /// Point Jacobian columns of the contact point on its body.
    cols: [Vec3; 2],
    /// Contact point, chassis frame.
    bc: Vec3,
    ex: Vec3,
    ey: Vec3,
    n: Vec3,
    r_e: f64,
    vcx: f64,
    vcy: f64,
    deflection: f64,
}

/// Kinematics of one unsprung body (chassis frame).
#[derive(Clone, Copy, Default)]
struct BodyKin {
    dof: usize,
    nd: usize,
    mass: f64,
    r: Vec3,
    jq: [Vec3; 2],
    rot: [Vec3; 2],
    kappa: Vec3,
    inertia: Mat3,
    n_hubs: usize,
    hub_wheel: [usize; 2],
    hub: [Vec3; 2],
    axis: [Vec3; 2],
    q_force: [f64; 2],
}

impl BodyKin {
    /// The body's suspension rates q̇ (the second is 0 for a one-DOF corner).
    #[inline]
    fn rates(&self, x: &Continuous) -> [f64; 2] {
        let q = &x.suspension_rate;
        [q[self.dof], if self.nd > 1 { q[self.dof + 1] } else { 0.0 }]
    }
}

/// Left and right road-wheel angles for a mean angle δ with Ackermann factor A:
/// the turn centre on the rear axle line at R = L/tan δ gives full-Ackermann angles; both are
/// then shifted so their mean is δ, and the split scaled by A.
#[inline]
fn steering(delta: f64, wheelbase: f64, track: f64, ackermann: f64) -> (f64, f64) {
    if delta.abs() < 1e-9 || ackermann == 0.0 {
        return (delta, delta);
    }
    let r = wheelbase * fastmath::cos(delta) / fastmath::sin(delta);
    let left = fastmath::atan(wheelbase / (r - 0.5 * track));
    let right = fastmath::atan(wheelbase / (r + 0.5 * track));
    // Angles past ±90° (r within half a track) fold back through atan; keep the branch of δ.
    let fold = |a: f64| {
        if a * delta < 0.0 {
            a + std::f64::consts::PI * delta.signum()
        } else {
            a
        }
    };
    let (left, right) = (fold(left), fold(right));
    let half = 0.5 * ackermann * (left - right);
    (delta + half, delta - half)
}

/// asin(x) = atan(x/√(1 − x²)), with the fast atan.
#[inline]
fn asin(x: f64) -> f64 {
    let x = x.clamp(-1.0, 1.0);
    fastmath::atan(x / (1.0 - x * x).max(1e-300).sqrt())
}

/// Wheel spin axis for a steer angle δ, rotated by `roll` about x: R_x(roll)·(−sin δ, cos δ, 0).
#[inline]
fn wheel_axis(delta: f64, roll_s: f64, roll_c: f64) -> Vec3 {
    let (s, c) = (fastmath::sin(delta), fastmath::cos(delta));
    Vec3::new(-s, c * roll_c, c * roll_s)
}

/// Stop force for a deflection `dev` beyond ±travel: stiffness ramping linearly to
/// `factor·k` over `ramp`, so force = factor·k·e²/(2·ramp) for an excess e < ramp.
#[inline]
fn stop_force(dev: f64, k: f64, m: &VehicleModel) -> f64 {
    let e = dev.abs() - m.travel;
    if e <= 0.0 {
        return 0.0;
    }
    let kf = m.stop_factor * k;
    let f = if e < m.stop_ramp {
        kf * e * e / (2.0 * m.stop_ramp)
    } else {
        kf * (e - 0.5 * m.stop_ramp)
    };
    f * dev.signum()
}

/// Potential energy of a stop at deflection `dev` (for the energy diagnostics).
fn stop_energy(dev: f64, k: f64, m: &VehicleModel) -> f64 {
    let e = dev.abs() - m.travel;
    if e <= 0.0 {
        return 0.0;
    }
    let kf = m.stop_factor * k;
    let r = m.stop_ramp;
    if e < r {
        kf * e * e * e / (6.0 * r)
    } else {
        kf * (r * r / 6.0 + 0.5 * (e * e - r * r) - 0.5 * r * (e - r))
    }
}

/// Fills each unsprung body's kinematics (its wheels steered to the state's angle) and
/// suspension generalized forces.
fn unsprung_kinematics(m: &VehicleModel, x: &Continuous, out: &mut [BodyKin; 4]) -> usize {
    let g = &m.params.geometry;
    let steer = steering(x.steer, g.wheelbase, g.track_front, m.params.steering.ackermann);
    for (k, body) in m.bodies.iter().enumerate() {
        let b = &mut out[k];
        match body {
            Unsprung::Axle(a) => {
                let (z, phi) = (x.suspension[a.dof], x.suspension[a.dof + 1]);
                let (zd, phid) = (x.suspension_rate[a.dof], x.suspension_rate[a.dof + 1]);
                let (s, c) = (fastmath::sin(phi), fastmath::cos(phi));
                let d = a.drop;
                b.dof = a.dof;
                b.nd = 2;
                b.mass = a.mass;
                b.r = Vec3::new(a.x, d * s, a.z_rc + z - d * c);
                b.jq = [Vec3::Z, Vec3::new(0.0, d * c, d * s)];
                b.rot = [Vec3::ZERO, Vec3::X];
                b.kappa = Vec3::new(0.0, -d * s, d * c) * (phid * phid);
                // R_x(φ) diag(I) R_x(φ)ᵀ in closed form.
                let (iy, iz) = (a.inertia.y, a.inertia.z);
                let off = (iy - iz) * s * c;
                b.inertia = Mat3([
                    [a.inertia.x, 0.0, 0.0],
                    [0.0, iy * c * c + iz * s * s, off],
                    [0.0, off, iy * s * s + iz * c * c],
                ]);
                b.n_hubs = 2;
                for (j, &w) in a.wheels.iter().enumerate() {
                    let y = if j == 0 { a.half_track } else { -a.half_track };
                    b.hub_wheel[j] = w;
                    b.hub[j] = b.r + Vec3::new(0.0, y * c, y * s);
                    let delta = if a.steered {
                        if j == 0 { steer.0 } else { steer.1 }
                    } else {
                        0.0
                    };
                    b.axis[j] = wheel_axis(delta, s, c);
                }
                // Springs at ±spring_half: compression c_s = z − d(cos φ − 1) + y_s sin φ + c₀.
                let (mut qz, mut qphi) = (0.0, 0.0);
                for side in [1.0, -1.0] {
                    let ys = side * a.spring_half;
                    let dev = z - d * (c - 1.0) + ys * s;
                    let dc_dphi = d * s + ys * c;
                    let rate = zd + dc_dphi * phid;
                    let f = a.spring * (dev + a.preload) + a.damper * rate + stop_force(dev, a.spring, m);
                    qz -= f;
                    qphi -= f * dc_dphi;
                }
                qphi -= a.anti_roll * phi;
                b.q_force = [qz, qphi];
            }
            Unsprung::Corner(cn) => {
                let s = x.suspension[cn.dof];
                b.dof = cn.dof;
                b.nd = 1;
                b.mass = cn.mass;
                b.r = Vec3::new(cn.x, cn.y, cn.z0 + s);
                b.jq = [Vec3::Z, Vec3::ZERO];
                b.rot = [Vec3::ZERO; 2];
                b.kappa = Vec3::ZERO;
                b.inertia = Mat3::default();
                b.n_hubs = 1;
                b.hub_wheel[0] = cn.wheel;
                b.hub[0] = b.r;
                let delta = if cn.steered {
                    if cn.wheel % 2 == 0 { steer.0 } else { steer.1 }
                } else {
                    0.0
                };
                let (gs, gc) = (
                    fastmath::sin(cn.camber_gain * s),
                    fastmath::cos(cn.camber_gain * s),
                );
                b.axis[0] = wheel_axis(delta, gs, gc);
                let f = cn.spring * (s + cn.preload)
                    + cn.damper * x.suspension_rate[cn.dof]
                    + stop_force(s, cn.spring, m);
                b.q_force = [-f, 0.0];
            }
        }
    }
    m.bodies.len()
}

/// Lowest point of a wheel toward its contact plane, the tyre deflection there, and the
/// chassis-frame position of that material point.
#[inline]
fn contact_point(plane: &ContactPlane, hub_w: Vec3, axis_w: Vec3, radius: f64) -> Option<(Vec3, f64)> {
    let n = plane.normal;
    let e = axis_w * n.dot(axis_w) - n;
    let en = e.norm();
    if en < 1e-6 {
        return None; // the wheel lies flat on the ground
    }
    let b = hub_w + e * (radius / en);
    Some((b, n.dot(plane.point - b)))
}

/// The steering actuator's rate: the commanded rate, or a first-order lag toward the commanded
/// angle, limited to the maximum rate and stopped at the angle limits.
#[inline]
fn steering_rate(p: &crate::params::VehicleParams, x: &Continuous, d: &Discrete) -> f64 {
    let st = &p.steering;
    let rate = match d.steer_rate_command {
        Some(r) => r.clamp(-st.max_rate, st.max_rate),
        None => ((d.steer_command - x.steer) / st.time_constant).clamp(-st.max_rate, st.max_rate),
    };
    if (x.steer >= st.max_angle && rate > 0.0) || (x.steer <= -st.max_angle && rate < 0.0) {
        0.0
    } else {
        rate
    }
}

/// The mass matrix M in the blocks the Schur solve uses: the 6×6 chassis block
/// [[M_vv I, M_vω], [M_vωᵀ, M_ωω]], per unsprung body its coupling columns M_ck and its own
/// block M_kk.
struct MassMatrix {
    mvv: f64,
    /// M_vω = −Σ m_k [r_k]×.
    mvw: Mat3,
    mww: Mat3,
    /// Per body and suspension DOF: the column of M_ck (v part, ω part).
    mck: [[(Vec3, Vec3); 2]; 4],
    mkk: [[[f64; 2]; 2]; 4],
}

/// The generalized forces f: on the chassis's v and ω, and on each body's suspension DOFs.
struct GeneralizedForces {
    fv: Vec3,
    fw: Vec3,
    fk: [[f64; 2]; 4],
}

/// Mass matrix and generalized forces of the sprung mass (gravity, aerodynamic drag, the
/// velocity-product terms) and of the unsprung bodies (gravity, bias accelerations, suspension
/// forces), before any contact force.
fn inertia_and_body_forces(
    p: &crate::params::VehicleParams,
    x: &Continuous,
    g_c: Vec3,
    kin: &[BodyKin],
) -> (MassMatrix, GeneralizedForces) {
    let (v, w) = (x.velocity, x.angular_velocity);
    let ms = p.mass.sprung;
    let is = Mat3::diag(Vec3::new(
        p.mass.sprung_inertia[0],
        p.mass.sprung_inertia[1],
        p.mass.sprung_inertia[2],
    ));
    let mut mm = MassMatrix {
        mvv: ms,
        mvw: Mat3::default(),
        mww: is,
        mck: [[(Vec3::ZERO, Vec3::ZERO); 2]; 4],
        mkk: [[[0.0; 2]; 2]; 4],
    };
    let aero = {
        let sp = v.norm();
        v * (-0.5 * p.aero.air_density * p.aero.drag_area * sp)
    };
    let mut f = GeneralizedForces {
        fv: g_c * ms - w.cross(v) * ms + aero,
        fw: -w.cross(is.mul_vec(w)),
        fk: [[0.0; 2]; 4],
    };
    for (k, b) in kin.iter().enumerate() {
        let qd = b.rates(x);
        let rel_v = b.jq[0] * qd[0] + b.jq[1] * qd[1];
        let rel_w = b.rot[0] * qd[0] + b.rot[1] * qd[1];
        let vel = v + w.cross(b.r) + rel_v;
        let a_bias = w.cross(rel_v) + b.kappa + w.cross(vel);
        let omega = w + rel_w;
        let alpha_bias = w.cross(rel_w);
        let gk = g_c * b.mass - a_bias * b.mass;
        let hk = -(b.inertia.mul_vec(alpha_bias)) - omega.cross(b.inertia.mul_vec(omega));
        f.fv += gk;
        f.fw += b.r.cross(gk) + hk;
        mm.mvv += b.mass;
        let sk = Mat3::skew(b.r);
        mm.mvw = mm.mvw + Mat3::skew(b.r * -b.mass);
        // [r]×ᵀ[r]× = |r|² I − r rᵀ
        let rr = Mat3([
            [b.r.y * b.r.y + b.r.z * b.r.z, -b.r.x * b.r.y, -b.r.x * b.r.z],
            [-b.r.x * b.r.y, b.r.x * b.r.x + b.r.z * b.r.z, -b.r.y * b.r.z],
            [-b.r.x * b.r.z, -b.r.y * b.r.z, b.r.x * b.r.x + b.r.y * b.r.y],
        ]);
        mm.mww = mm.mww + b.inertia + rr * b.mass;
        for i in 0..b.nd {
            mm.mck[k][i] = (
                b.jq[i] * b.mass,
                sk.mul_vec(b.jq[i]) * b.mass + b.inertia.mul_vec(b.rot[i]),
            );
            f.fk[k][i] = b.jq[i].dot(gk) + b.rot[i].dot(hk) + b.q_force[i];
            for j in 0..b.nd {
                mm.mkk[k][i][j] = b.mass * b.jq[i].dot(b.jq[j]) + b.rot[i].dot(b.inertia.mul_vec(b.rot[j]));
            }
        }
    }
    (mm, f)
}

/// Tyre contact: per wheel its contact geometry on its plane (the material point's velocity,
/// the contact frame, the deflection) and the tyre model's input, the normal load from the
/// vertical stiffness and damping.
fn tire_contacts(
    m: &VehicleModel,
    env: &Env<'_>,
    x: &Continuous,
    rot: &Mat3,
    kin: &[BodyKin],
    geo: &mut [WheelGeo; WHEELS],
    inputs: &mut [TireInput; WHEELS],
) {
    let t = &m.params.tire;
    let (v, w) = (x.velocity, x.angular_velocity);
    for (k, b) in kin.iter().enumerate() {
        let qd = b.rates(x);
        for h in 0..b.n_hubs {
            let wi = b.hub_wheel[h];
            let plane = &env.contacts[wi];
            let hub_w = x.position + rot.mul_vec(b.hub[h]);
            let axis_w = rot.mul_vec(b.axis[h]);
            let g = &mut geo[wi];
            g.body = k;
            let Some((bw, depth)) = contact_point(plane, hub_w, axis_w, t.radius) else {
                g.in_contact = false;
                continue;
            };
            g.in_contact = true;
            let bc = rot.tmul_vec(bw - x.position);
            // Velocity of the material point at B (without the wheel's spin).
            let mut vb = v + w.cross(bc);
            for i in 0..b.nd {
                g.cols[i] = b.jq[i] + b.rot[i].cross(bc - b.r);
                vb += g.cols[i] * qd[i];
            }
            let vb_w = rot.mul_vec(vb);
            let n = plane.normal;
            let defl = depth.clamp(0.0, t.radius);
            g.r_e = t.radius - defl / ROLLING_RADIUS_DEFLECTION_DIVISOR;
            g.ex = axis_w.cross(n).normalized();
            g.ey = n.cross(g.ex);
            g.n = n;
            g.bc = bc;
            g.deflection = defl;
            g.vcx = g.ex.dot(vb_w);
            g.vcy = g.ey.dot(vb_w);
            let fz = if depth > 0.0 {
                (t.vertical_stiffness * depth - t.vertical_damping * n.dot(vb_w)).max(0.0)
            } else {
                0.0
            };
            inputs[wi] = TireInput {
                fz,
                kappa: x.slip[wi],
                tan_alpha: x.slip_angle[wi],
                camber: -asin(axis_w.dot(n)),
                mu: plane.mu,
                slip_velocity_x: g.r_e * x.wheel_speed[wi] - g.vcx,
                slip_velocity_y: g.vcy,
                speed: g.vcx.abs(),
            };
        }
    }
}

/// Applies the four tyres' forces at their material contact points (chassis and suspension
/// generalized forces), and gives the slips' relaxation rates and each wheel's load torque.
#[allow(clippy::too_many_arguments)] // the stage's inputs and its three outputs, each distinct
fn apply_tire_forces(
    m: &VehicleModel,
    x: &Continuous,
    rot: &Mat3,
    kin: &[BodyKin],
    geo: &[WheelGeo; WHEELS],
    inputs: &[TireInput; WHEELS],
    f: &mut GeneralizedForces,
    load_torque: &mut [f64; WHEELS],
    out: &mut Continuous,
    diag: &mut Diagnostics,
) {
    let t = &m.params.tire;
    let forces = tire::forces4(t, inputs);
    for wi in 0..WHEELS {
        let g = &geo[wi];
        if !g.in_contact {
            diag.wheel_load[wi] = 0.0;
            diag.tire_force[wi] = (0.0, 0.0);
            diag.tire_deflection[wi] = 0.0;
            out.slip[wi] = -x.slip[wi] * AIRBORNE_SLIP_DECAY_RATE;
            out.slip_angle[wi] = -x.slip_angle[wi] * AIRBORNE_SLIP_DECAY_RATE;
            continue;
        }
        let (fx, fy) = forces[wi];
        let fz = inputs[wi].fz;
        let f_c = rot.tmul_vec(g.ex * fx + g.ey * fy + g.n * fz);
        f.fv += f_c;
        f.fw += g.bc.cross(f_c);
        for i in 0..kin[g.body].nd {
            f.fk[g.body][i] += g.cols[i].dot(f_c);
        }
        // Slip relaxation (Pacejka's contact-patch model).
        out.slip[wi] = (inputs[wi].slip_velocity_x - g.vcx.abs() * x.slip[wi]) / t.relaxation_longitudinal;
        out.slip_angle[wi] = (g.vcy - g.vcx.abs() * x.slip_angle[wi]) / t.relaxation_lateral;
        // Rolling resistance opposes the spin, smoothed through zero.
        let om = x.wheel_speed[wi] / ROLLING_RESISTANCE_SMOOTHING_SPIN;
        let rolling = fz * t.radius * t.rolling_resistance * om / (1.0 + om.abs());
        load_torque[wi] = fx * g.r_e + rolling;
        diag.wheel_load[wi] = fz;
        diag.tire_force[wi] = (fx, fy);
        diag.tire_deflection[wi] = g.deflection;
    }
}

/// Body–ground contact: penalty normal force and regularized Coulomb friction at every body
/// sample point below the terrain, added to the chassis forces.
fn body_contact(
    env: &Env<'_>,
    x: &Continuous,
    rot: &Mat3,
    f: &mut GeneralizedForces,
    diag: &mut Diagnostics,
) {
    let (v, w) = (x.velocity, x.angular_velocity);
    for &(pc, roof) in env.body_points {
        let pw = x.position + rot.mul_vec(pc);
        let (h, gx, gy) = env.terrain.height_grad(pw.x, pw.y);
        let pen = h - pw.z;
        if pen <= 0.0 {
            continue;
        }
        let n = Vec3::new(-gx, -gy, 1.0).normalized();
        let vp = rot.mul_vec(v + w.cross(pc));
        let vn = n.dot(vp);
        let fn_ = (BODY_STIFFNESS * pen - BODY_DAMPING * vn).max(0.0);
        let vt = vp - n * vn;
        let ft = vt * (-BODY_FRICTION * fn_ / vt.norm().max(BODY_FRICTION_REGULARIZATION_SPEED));
        let f_c = rot.tmul_vec(n * fn_ + ft);
        f.fv += f_c;
        f.fw += pc.cross(f_c);
        diag.body_contact_force += fn_;
        diag.roof_contact |= roof;
    }
}

/// Solves M u̇ = f by the Schur complement on the 6 chassis speeds: eliminates each unsprung
/// body's 1×1/2×2 block, solves the 6×6 SPD system by Cholesky, then back-substitutes the
/// suspension accelerations (written to `out.suspension_rate`). Returns (v̇, ω̇).
fn schur_solve(
    mm: &MassMatrix,
    f: &GeneralizedForces,
    kin: &[BodyKin],
    out: &mut Continuous,
) -> (Vec3, Vec3) {
    let mut s = [[0.0; 6]; 6];
    for i in 0..3 {
        s[i][i] = mm.mvv;
        for j in 0..3 {
            s[i][3 + j] = mm.mvw.0[i][j];
            s[3 + j][i] = mm.mvw.0[i][j];
            s[3 + i][3 + j] = mm.mww.0[i][j];
        }
    }
    let (fv, fw) = (f.fv, f.fw);
    let mut g = [fv.x, fv.y, fv.z, fw.x, fw.y, fw.z];
    let mut inv = [[[0.0; 2]; 2]; 4];
    for (k, b) in kin.iter().enumerate() {
        let (nd, mkk) = (b.nd, &mm.mkk[k]);
        inv[k] = if nd == 1 {
            [[1.0 / mkk[0][0], 0.0], [0.0, 0.0]]
        } else {
            let det = mkk[0][0] * mkk[1][1] - mkk[0][1] * mkk[1][0];
            [
                [mkk[1][1] / det, -mkk[0][1] / det],
                [-mkk[1][0] / det, mkk[0][0] / det],
            ]
        };
        // Columns of M_ck as 6-vectors.
        let col = |i: usize| -> [f64; 6] {
            let (a, b) = mm.mck[k][i];
            [a.x, a.y, a.z, b.x, b.y, b.z]
        };
        let c = [col(0), col(1)];
        // W = M_kk⁻¹ M_kc (nd × 6) and M_kk⁻¹ f_k; then S −= M_ck W, g −= M_ck M_kk⁻¹ f_k.
        let mut wrow = [[0.0; 6]; 2];
        let mut finv = [0.0; 2];
        for i in 0..nd {
            for j in 0..nd {
                let mij = inv[k][i][j];
                for q in 0..6 {
                    wrow[i][q] += mij * c[j][q];
                }
                finv[i] += mij * f.fk[k][j];
            }
        }
        for i in 0..nd {
            for r in 0..6 {
                let cr = c[i][r];
                for q in r..6 {
                    s[r][q] -= cr * wrow[i][q];
                }
                g[r] -= cr * finv[i];
            }
        }
    }
    // Only the upper triangle was updated; mirror it.
    for r in 0..6 {
        for q in 0..r {
            s[r][q] = s[q][r];
        }
    }
    let uc = cholesky_solve(s, g);
    let vdot = Vec3::new(uc[0], uc[1], uc[2]);
    let wdot = Vec3::new(uc[3], uc[4], uc[5]);
    for (k, b) in kin.iter().enumerate() {
        let mut rhs = [0.0; 2];
        for i in 0..b.nd {
            let (cv, cw) = mm.mck[k][i];
            rhs[i] = f.fk[k][i] - cv.dot(vdot) - cw.dot(wdot);
        }
        for i in 0..b.nd {
            let acc: f64 = (0..b.nd).map(|j| inv[k][i][j] * rhs[j]).sum();
            out.suspension_rate[b.dof + i] = acc;
        }
    }
    (vdot, wdot)
}

/// The derivative of the continuous state, in the stages of the module doc.
pub(crate) fn derivatives(
    m: &VehicleModel,
    env: &Env<'_>,
    x: &Continuous,
    d: &Discrete,
    out: &mut Continuous,
    diag: &mut Diagnostics,
) {
    let p = &m.params;
    let rot = x.orientation.to_matrix();
    let g_c = rot.tmul_vec(env.gravity);

    out.steer = steering_rate(p, x, d);
    let mut kin_buf = [BodyKin::default(); 4];
    let nb = unsprung_kinematics(m, x, &mut kin_buf);
    let kin = &kin_buf[..nb];

    let (mm, mut f) = inertia_and_body_forces(p, x, g_c, kin);

    let mut geo = [WheelGeo::default(); WHEELS];
    let mut inputs = [TireInput::default(); WHEELS];
    tire_contacts(m, env, x, &rot, kin, &mut geo, &mut inputs);
    let mut load_torque = [0.0; WHEELS];
    apply_tire_forces(
        m,
        x,
        &rot,
        kin,
        &geo,
        &inputs,
        &mut f,
        &mut load_torque,
        out,
        diag,
    );

    // Body–ground contact is only evaluated when the body is near the ground this step.
    diag.body_contact_force = 0.0;
    diag.roof_contact = false;
    if d.body_contact_active {
        body_contact(env, x, &rot, &mut f, diag);
    }

    let (vdot, wdot) = schur_solve(&mm, &f, kin, out);
    for b in kin {
        for i in 0..b.nd {
            out.suspension[b.dof + i] = x.suspension_rate[b.dof + i];
        }
    }
    out.position = rot.mul_vec(x.velocity);
    out.orientation = x.orientation.derivative(x.angular_velocity);
    out.velocity = vdot;
    out.angular_velocity = wdot;
    diag.velocity_rate = vdot;
    diag.angular_acceleration = wdot;

    crate::powertrain::wheel_dynamics(m, x, d, &load_torque, out, &mut diag.net_wheel_torque);
}

/// Solves the SPD system S u = g (6×6) by Cholesky, S = L Lᵀ.
fn cholesky_solve(mut a: [[f64; 6]; 6], mut b: [f64; 6]) -> [f64; 6] {
    let mut inv_diag = [0.0; 6];
    for j in 0..6 {
        let mut d = a[j][j];
        for k in 0..j {
            d -= a[j][k] * a[j][k];
        }
        let inv = 1.0 / d.sqrt();
        inv_diag[j] = inv;
        for i in j + 1..6 {
            let mut s = a[i][j];
            for k in 0..j {
                s -= a[i][k] * a[j][k];
            }
            a[i][j] = s * inv;
        }
    }
    for i in 0..6 {
        let mut s = b[i];
        for k in 0..i {
            s -= a[i][k] * b[k];
        }
        b[i] = s * inv_diag[i];
    }
    for i in (0..6).rev() {
        let mut s = b[i];
        for k in i + 1..6 {
            s -= a[k][i] * b[k];
        }
        b[i] = s * inv_diag[i];
    }
    b
}

/// Mechanical energy of the vehicle [J]: kinetic (sprung, unsprung, wheel spin) plus gravity
/// (relative to z = 0, for gravity along −z of magnitude `g`), springs, stops, anti-roll bars and
/// tyre deflection. For the conservation tests.
pub fn mechanical_energy(m: &VehicleModel, contacts: &[ContactPlane; WHEELS], g: f64, x: &Continuous) -> f64 {
    let p = &m.params;
    let rot = x.orientation.to_matrix();
    let (v, w) = (x.velocity, x.angular_velocity);
    let is = Vec3::new(
        p.mass.sprung_inertia[0],
        p.mass.sprung_inertia[1],
        p.mass.sprung_inertia[2],
    );
    let mut e = 0.5 * p.mass.sprung * v.norm2()
        + 0.5 * (is.x * w.x * w.x + is.y * w.y * w.y + is.z * w.z * w.z)
        + p.mass.sprung * g * x.position.z;
    let mut kin = [BodyKin::default(); 4];
    let nb = unsprung_kinematics(m, x, &mut kin);
    for k in 0..nb {
        let b = &kin[k];
        let qd = b.rates(x);
        let vel = v + w.cross(b.r) + b.jq[0] * qd[0] + b.jq[1] * qd[1];
        let om = w + b.rot[0] * qd[0] + b.rot[1] * qd[1];
        e += 0.5 * b.mass * vel.norm2() + 0.5 * om.dot(b.inertia.mul_vec(om));
        e += b.mass * g * (x.position + rot.mul_vec(b.r)).z;
        for h in 0..b.n_hubs {
            let wi = b.hub_wheel[h];
            let hub_w = x.position + rot.mul_vec(b.hub[h]);
            let contact = contact_point(&contacts[wi], hub_w, rot.mul_vec(b.axis[h]), p.tire.radius);
            if let Some((_, depth)) = contact.filter(|c| c.1 > 0.0) {
                e += 0.5 * p.tire.vertical_stiffness * depth * depth;
            }
        }
    }
    for wi in 0..WHEELS {
        e += 0.5 * p.tire.spin_inertia * x.wheel_speed[wi] * x.wheel_speed[wi];
    }
    for body in &m.bodies {
        match body {
            Unsprung::Axle(a) => {
                let (z, phi) = (x.suspension[a.dof], x.suspension[a.dof + 1]);
                let (s, c) = phi.sin_cos();
                for side in [1.0, -1.0] {
                    let dev = z - a.drop * (c - 1.0) + side * a.spring_half * s;
                    e += 0.5 * a.spring * (dev + a.preload).powi(2) + stop_energy(dev, a.spring, m);
                }
                e += 0.5 * a.anti_roll * phi * phi;
            }
            Unsprung::Corner(cn) => {
                let s = x.suspension[cn.dof];
                e += 0.5 * cn.spring * (s + cn.preload).powi(2) + stop_energy(s, cn.spring, m);
            }
        }
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ackermann_angles_meet_at_one_turn_centre() {
        let (l, t) = (2.794, 1.486);
        let (left, right) = steering(0.3, l, t, 1.0);
        assert!(((left + right) / 2.0 - 0.3).abs() < 1e-12);
        // Full Ackermann: cot δ_o − cot δ_i = T/L (within the mean-shift approximation).
        let rel = (1.0 / right.tan() - 1.0 / left.tan()) / (t / l) - 1.0;
        assert!(rel.abs() < 0.02, "{rel}");
        assert_eq!(steering(0.3, l, t, 0.0), (0.3, 0.3));
    }

    #[test]
    fn cholesky_solves_an_spd_system() {
        let mut a = [[0.0; 6]; 6];
        for i in 0..6 {
            for j in 0..6 {
                a[i][j] = 1.0 / (1.0 + (i as f64 - j as f64).abs()) + if i == j { 3.0 } else { 0.0 };
            }
        }
        let x = [1.0, -2.0, 0.5, 3.0, -1.0, 0.25];
        let mut b = [0.0; 6];
        for i in 0..6 {
            b[i] = (0..6).map(|j| a[i][j] * x[j]).sum();
        }
        let y = cholesky_solve(a, b);
        for i in 0..6 {
            assert!((y[i] - x[i]).abs() < 1e-12);
        }
    }

    #[test]
    fn stop_energy_is_the_integral_of_the_stop_force() {
        let m = VehicleModel::new(crate::params::VehicleParams::defender110()).unwrap();
        let k = 28_000.0;
        for dev in [0.125, 0.14, 0.2, -0.16] {
            let h = 1e-6;
            let num = (stop_energy(dev + h, k, &m) - stop_energy(dev - h, k, &m)) / (2.0 * h);
            assert!(
                (num - stop_force(dev, k, &m)).abs() < 1e-3 * stop_force(dev, k, &m).abs().max(1.0),
                "{dev}"
            );
        }
    }
}
