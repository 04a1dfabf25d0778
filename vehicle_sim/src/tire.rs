//! Tyre forces in the contact frame (x along the wheel heading in the road plane, y to its left,
//! z along the road normal) from the relaxed slips of the contact patch.
//!
//! **Slip states.** The longitudinal slip κ' and the lateral slip tangent α' (= tan α, positive
//! when the contact patch slides to the left) follow Pacejka's first-order contact-patch model
//! `σ_κ κ̇' = (R_e ω − V_cx) − |V_cx| κ'`, `σ_α α̇' = V_cy − |V_cx| α'`
//! (steady state κ' = (R_e ω − V_cx)/|V_cx|, α' = V_cy/|V_cx|). No division by speed appears,
//! so the model is well posed at standstill, where the slips act as springs (σ·κ' is the
//! tread deflection) that hold the vehicle on a slope.
//!
//! **Magic Formula** (PAC2002 / MF 5.2 subset, turn slip off), with the friction scaling
//! λ_μ = road μ applied to the peak factors D and the stiffnesses K left unscaled:
//! pure slip `F_x0 = D_x sin(C_x atan(B_x κ_x − E_x(B_x κ_x − atan B_x κ_x))) + S_Vx` and likewise
//! F_y0 in α; combined slip by the weighting functions `F_x = G_xα F_x0`, `F_y = G_yκ F_y0 + S_Vyκ`,
//! `G = cos(C atan(B s − E(B s − atan B s))) / cos(…at the shift…)`, clamped at 0 (the formula's
//! cosine would otherwise turn negative beyond its fitted range). Following CommonRoad, the
//! camber-independent parts of the lateral shifts S_Hy, S_Vy carry sign(γ), so an uncambered
//! tyre has none; we smooth the sign to γ/(|γ| + 0.01 rad) so rounding noise in γ ≈ 0 cannot
//! flip a 4 % lateral force on and off.

use crate::fastmath::{atan, cos_reduced, sin_reduced};
use crate::lanes::{F4, Real};
use crate::params::{MagicFormula, TireModel, TireParams};

/// What the tyre sees at one instant.
#[derive(Clone, Copy, Debug, Default)]
pub struct TireInput {
    /// Normal load F_z ≥ 0 [N].
    pub fz: f64,
    /// Relaxed longitudinal slip κ'.
    pub kappa: f64,
    /// Relaxed lateral slip tangent α' (tan of the slip angle).
    pub tan_alpha: f64,
    /// Camber γ [rad].
    pub camber: f64,
    /// Road friction coefficient (λ_μ).
    pub mu: f64,
    /// Longitudinal slip velocity R_e ω − V_cx [m/s] (Coulomb model and low-speed damping).
    pub slip_velocity_x: f64,
    /// Lateral velocity V_cy of the contact patch [m/s].
    pub slip_velocity_y: f64,
    /// Forward speed |V_cx| of the contact patch [m/s].
    pub speed: f64,
}

/// (F_x, F_y) in the contact frame [N] for all four wheels at once.
pub fn forces4(p: &TireParams, i: &[TireInput; 4]) -> [(f64, f64); 4] {
    let mut out = [(0.0, 0.0); 4];
    match &p.model {
        TireModel::MagicFormula(mf) => {
            let lane = |f: fn(&TireInput) -> f64| F4::new([f(&i[0]), f(&i[1]), f(&i[2]), f(&i[3])]);
            // Unloaded lanes get a dummy load (their force is zeroed below) so no lane divides
            // by zero.
            let fz = lane(|t| if t.fz > 0.0 && t.mu > 0.0 { t.fz } else { 1.0 });
            let mu = lane(|t| if t.mu > 0.0 { t.mu } else { 1.0 });
            let (fx, fy) = magic_formula_lanes(
                mf,
                fz,
                lane(|t| t.kappa),
                lane(|t| t.tan_alpha),
                lane(|t| t.camber),
                mu,
            );
            let (fx, fy) = (fx.to_array(), fy.to_array());
            for w in 0..4 {
                out[w] = if i[w].fz > 0.0 && i[w].mu > 0.0 {
                    (fx[w], fy[w])
                } else {
                    (0.0, 0.0)
                };
            }
        }
        TireModel::Coulomb { slip_speed } => {
            for w in 0..4 {
                out[w] = coulomb(&i[w], *slip_speed);
            }
            return out;
        }
    }
    for w in 0..4 {
        out[w] = low_speed_damping(p, &i[w], out[w]);
    }
    out
}

/// (F_x, F_y) in the contact frame [N] for one wheel.
pub fn forces(p: &TireParams, i: &TireInput) -> (f64, f64) {
    if i.fz <= 0.0 || i.mu <= 0.0 {
        return (0.0, 0.0);
    }
    match &p.model {
        TireModel::MagicFormula(mf) => low_speed_damping(p, i, magic_formula(mf, i)),
        TireModel::Coulomb { slip_speed } => coulomb(i, *slip_speed),
    }
}

/// Regularized Coulomb friction opposite to the sliding of the patch (−slip_velocity_x is the
/// patch speed relative to the road along x).
fn coulomb(i: &TireInput, slip_speed: f64) -> (f64, f64) {
    if i.fz <= 0.0 || i.mu <= 0.0 {
        return (0.0, 0.0);
    }
    let (sx, sy) = (-i.slip_velocity_x, i.slip_velocity_y);
    let s = (sx * sx + sy * sy).sqrt().max(slip_speed);
    let f = i.mu * i.fz / s;
    (-f * sx, -f * sy)
}

/// Low-speed damping of the slip velocities, fading out by `low_speed`, capped at half the
/// friction force so it never adds grip.
fn low_speed_damping(p: &TireParams, i: &TireInput, (mut fx, mut fy): (f64, f64)) -> (f64, f64) {
    let fade = (1.0 - i.speed / p.low_speed).max(0.0);
    if fade > 0.0 && i.fz > 0.0 {
        let cap = 0.5 * i.mu * i.fz;
        fx += (p.low_speed_damping * fade * i.slip_velocity_x).clamp(-cap, cap);
        fy += (-p.low_speed_damping * fade * i.slip_velocity_y).clamp(-cap, cap);
    }
    (fx, fy)
}

/// cos(C atan(B s − E (B s − atan(B s)))).
#[inline(always)]
fn weighting_shape<R: Real>(b: R, c: f64, e: f64, s: R) -> R {
    let bs = b * s;
    cos_reduced(R::c(c) * atan(bs - R::c(e) * (bs - atan(bs))))
}

/// The Magic Formula with combined slip for one wheel.
pub fn magic_formula(p: &MagicFormula, i: &TireInput) -> (f64, f64) {
    magic_formula_lanes(p, i.fz, i.kappa, i.tan_alpha, i.camber, i.mu)
}

/// The Magic Formula with combined slip, for scalars or four lanes. Requires every shape factor
/// C ≤ 2 (validated), so the sine and cosine arguments stay within ±π.
#[inline(always)]
pub fn magic_formula_lanes<R: Real>(p: &MagicFormula, fz: R, kappa: R, tan_alpha: R, g: R, mu: R) -> (R, R) {
    let c = R::c;
    let one = c(1.0);
    let dfz = (fz - c(p.fz0)) / c(p.fz0);
    let alpha = atan(tan_alpha);

    // Pure longitudinal slip.
    let kx = kappa + c(p.p_hx1);
    let cx = p.p_cx1;
    let dx = (c(p.p_dx1) + c(p.p_dx2) * dfz) * (one - c(p.p_dx3) * g * g) * mu * fz;
    let bx = fz * c(p.p_kx1) / (c(cx) * dx);
    let bxk = bx * kx;
    let fx0 = dx * sin_reduced(c(cx) * atan(bxk - c(p.p_ex1) * (bxk - atan(bxk)))) + fz * c(p.p_vx1);

    // Pure lateral slip; the camber sign smoothed as γ/(|γ| + 0.01).
    let sg = g / (g.abs() + c(0.01));
    let shy = sg * c(p.p_hy1) + c(p.p_hy3) * g;
    let svy = fz * (sg * c(p.p_vy1) + c(p.p_vy3) * g);
    let ay = alpha + shy;
    let cy = p.p_cy1;
    let mu_y = (c(p.p_dy1) + c(p.p_dy2) * dfz) * (one - c(p.p_dy3) * g * g) * mu;
    let dy = mu_y * fz;
    let ky = match p.p_ky2 {
        // sin(2 atan x) = 2x/(1 + x²)
        Some(k2) => {
            let x = fz / c(k2 * p.fz0);
            c(p.p_ky1 * p.fz0 * 2.0) * x / (one + x * x)
        }
        None => c(p.p_ky1) * fz,
    };
    let by = ky / (c(cy) * dy);
    let bya = by * ay;
    let fy0 = dy * sin_reduced(c(cy) * atan(bya - c(p.p_ey1) * (bya - atan(bya)))) + svy;

    // Combined slip; cos(atan x) = 1/√(1 + x²).
    let rbx2k = c(p.r_bx2) * kappa;
    let bxa = c(p.r_bx1) / (one + rbx2k * rbx2k).sqrt();
    let gxa = (weighting_shape(bxa, p.r_cx1, p.r_ex1, alpha + c(p.r_hx1))
        / weighting_shape(bxa, p.r_cx1, p.r_ex1, c(p.r_hx1)))
    .max(c(0.0));
    let rby = c(p.r_by2) * (alpha - c(p.r_by3));
    let byk = c(p.r_by1) / (one + rby * rby).sqrt();
    let gyk = (weighting_shape(byk, p.r_cy1, p.r_ey1, kappa + c(p.r_hy1))
        / weighting_shape(byk, p.r_cy1, p.r_ey1, c(p.r_hy1)))
    .max(c(0.0));
    let rva = c(p.r_vy4) * alpha;
    let dvyk = mu_y * fz * (c(p.r_vy1) + c(p.r_vy3) * g) / (one + rva * rva).sqrt();
    let svyk = dvyk * sin_reduced(c(p.r_vy5) * atan(c(p.r_vy6) * kappa));
    (gxa * fx0, gyk * fy0 + svyk)
}

/// Slope dF_y/dα at zero slip for load `fz`: the cornering stiffness |K_y| [N/rad] (the same
/// stiffness linear single-track theory uses).
pub fn cornering_stiffness(p: &MagicFormula, fz: f64) -> f64 {
    match p.p_ky2 {
        Some(k2) => {
            let x = fz / (k2 * p.fz0);
            (p.p_ky1 * p.fz0 * 2.0 * x / (1.0 + x * x)).abs()
        }
        None => (p.p_ky1 * fz).abs(),
    }
}

/// Friction coefficient of a locked wheel sliding straight, F_x(κ = −1)/F_z, for road μ.
pub fn locked_wheel_friction(p: &MagicFormula, fz: f64, mu: f64) -> f64 {
    let i = TireInput {
        fz,
        kappa: -1.0,
        mu,
        ..Default::default()
    };
    -magic_formula(p, &i).0 / fz
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::VehicleParams;

    fn input(kappa: f64, tan_alpha: f64) -> TireInput {
        TireInput {
            fz: 5000.0,
            kappa,
            tan_alpha,
            camber: 0.0,
            mu: 1.0,
            slip_velocity_x: 0.0,
            slip_velocity_y: 0.0,
            speed: 20.0,
        }
    }

    #[test]
    fn small_slip_slopes_are_the_stiffnesses() {
        let mf = MagicFormula::commonroad();
        let h = 1e-5;
        // dF_x/dκ at κ = −S_Hx is B·C·D = K_x = p_kx1 F_z (CommonRoad's longitudinal slip
        // stiffness), up to the combined-slip weighting at α = 0.
        let (f1, _) = magic_formula(&mf, &input(-mf.p_hx1 + h, 0.0));
        let (f0, _) = magic_formula(&mf, &input(-mf.p_hx1 - h, 0.0));
        let kx = (f1 - f0) / (2.0 * h);
        assert!((kx / (mf.p_kx1 * 5000.0) - 1.0).abs() < 0.02, "K_x {kx}");
        let (_, g1) = magic_formula(&mf, &input(0.0, h));
        let (_, g0) = magic_formula(&mf, &input(0.0, -h));
        let ky = (g1 - g0) / (2.0 * h);
        assert!(
            (ky.abs() / cornering_stiffness(&mf, 5000.0) - 1.0).abs() < 0.02,
            "K_y {ky}"
        );
        // Lateral force opposes a slide to the left.
        assert!(magic_formula(&mf, &input(0.0, 0.05)).1 < 0.0);
    }

    #[test]
    fn forces_saturate_near_mu_times_load_and_scale_with_road_friction() {
        let mf = MagicFormula::commonroad();
        let peak = (0..200)
            .map(|k| magic_formula(&mf, &input(k as f64 * 0.005, 0.0)).0)
            .fold(0.0f64, f64::max);
        assert!((peak / 5000.0 - mf.p_dx1).abs() < 0.05, "peak {peak}");
        let mut low = input(0.15, 0.0);
        low.mu = 0.7;
        let scaled = (0..200)
            .map(|k| {
                magic_formula(
                    &mf,
                    &TireInput {
                        kappa: k as f64 * 0.005,
                        ..low
                    },
                )
                .0
            })
            .fold(0.0f64, f64::max);
        assert!((scaled / peak - 0.7).abs() < 0.02);
        // Combined slip reduces the longitudinal force.
        let pure = magic_formula(&mf, &input(0.05, 0.0)).0;
        let comb = magic_formula(&mf, &input(0.05, 0.1)).0;
        assert!(comb < pure && comb > 0.0);
    }

    #[test]
    fn coulomb_tire_opposes_the_slide() {
        let mut p = VehicleParams::autorally().tire;
        p.model = TireModel::Coulomb { slip_speed: 0.05 };
        let i = TireInput {
            fz: 50.0,
            mu: 0.7,
            slip_velocity_x: -1.0,
            slip_velocity_y: 1.0,
            speed: 2.0,
            ..Default::default()
        };
        let (fx, fy) = forces(&p, &i);
        assert!((fx.hypot(fy) - 35.0).abs() < 1e-9);
        assert!(fx < 0.0 && fy < 0.0);
    }
}
