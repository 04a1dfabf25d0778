//! Vehicle parameters as data: presets for the Land Rover Defender 110, a 1:5 AutoRally-like
//! robot and CommonRoad's vehicles 1–3, serde-loadable from JSON and validated on load.
//!
//! Values marked **[est]** are estimates (no published figure was found; they are chosen to be
//! physically plausible for the vehicle); all of them are parameters, not constants. Positions of the sprung mass use its own centre of gravity (as CommonRoad
//! does); [`VehicleParams::total_cg`] gives the whole vehicle's.

use crate::SimError;
use serde::{Deserialize, Serialize};

/// Everything that defines a vehicle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleParams {
    /// Name, for reports.
    pub name: String,
    /// Masses and inertias.
    pub mass: MassParams,
    /// Dimensions.
    pub geometry: Geometry,
    /// Springs, dampers, stops.
    pub suspension: Suspension,
    /// Tyres (all four alike).
    pub tire: TireParams,
    /// Steering actuator.
    pub steering: Steering,
    /// Engine or motor, gearbox, driveline.
    pub powertrain: Powertrain,
    /// Brakes.
    pub brakes: Brakes,
    /// Aerodynamic drag.
    pub aero: Aero,
    /// The low-level PI speed controller of the paper.
    pub speed_control: SpeedControl,
    /// Integration step [s] (RK4). Paper-level requirement: ≤ 1 ms.
    pub step: f64,
}

/// Masses [kg] and inertias [kg m²].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MassParams {
    /// Sprung mass m_s.
    pub sprung: f64,
    /// Unsprung mass of the front axle (beam axle: the whole axle with wheels; independent:
    /// both corners together).
    pub unsprung_front: f64,
    /// Unsprung mass of the rear axle (as the front).
    pub unsprung_rear: f64,
    /// Sprung-mass principal inertias about its CG (I_xx, I_yy, I_zz).
    pub sprung_inertia: [f64; 3],
    /// Roll inertia of a front beam axle about its CG (unused for independent corners).
    pub axle_roll_inertia_front: f64,
    /// Roll inertia of a rear beam axle about its CG.
    pub axle_roll_inertia_rear: f64,
}

/// Dimensions [m].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geometry {
    /// Wheelbase L.
    pub wheelbase: f64,
    /// Distance from the sprung-mass CG to the front axle (a_s; the rear is L − a_s).
    pub sprung_cg_to_front: f64,
    /// Height of the sprung-mass CG above flat ground at rest.
    pub sprung_cg_height: f64,
    /// Front track width.
    pub track_front: f64,
    /// Rear track width.
    pub track_rear: f64,
    /// Body length (collision box).
    pub body_length: f64,
    /// Body width.
    pub body_width: f64,
    /// Roof height above ground at rest.
    pub body_height: f64,
    /// Underside height above ground at rest (ground clearance).
    pub ground_clearance: f64,
    /// Front overhang: body front ahead of the front axle.
    pub front_overhang: f64,
}

/// Suspension layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum SuspensionKind {
    /// A rigid axle per end with heave and roll about a roll centre (Defender, CommonRoad MB).
    BeamAxle,
    /// Four corners each travelling along the body's vertical (1:5 robot).
    Independent,
}

/// Springs [N/m], dampers [N s/m], stops, roll stiffness.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Suspension {
    /// Layout.
    pub kind: SuspensionKind,
    /// Spring rate per side, front (at the spring).
    pub spring_front: f64,
    /// Spring rate per side, rear.
    pub spring_rear: f64,
    /// Damper rate per side, front.
    pub damper_front: f64,
    /// Damper rate per side, rear.
    pub damper_rear: f64,
    /// Lateral distance between the left and right springs (beam axle); independent corners
    /// have their springs at the wheels.
    pub spring_track: f64,
    /// Free travel each way from the static position before the bump/rebound stops.
    pub travel: f64,
    /// Stop stiffness as a multiple of the spring rate, reached linearly over `stop_ramp`.
    pub stop_stiffness_factor: f64,
    /// Stop engagement length over which its stiffness ramps up.
    pub stop_ramp: f64,
    /// Roll-centre height above ground, front (beam axle).
    pub roll_center_front: f64,
    /// Roll-centre height above ground, rear.
    pub roll_center_rear: f64,
    /// Anti-roll stiffness between sprung mass and axle, front [N m/rad].
    pub anti_roll_front: f64,
    /// Anti-roll stiffness, rear [N m/rad].
    pub anti_roll_rear: f64,
    /// Camber change per metre of corner travel, independent corners [rad/m].
    pub camber_gain: f64,
}

/// Which tyre force model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
// Parameter data read once per vehicle; boxing the coefficients would only obscure the files.
#[allow(clippy::large_enum_variant)]
pub enum TireModel {
    /// Pacejka Magic Formula (PAC2002 subset, combined slip), see [`crate::tire`].
    MagicFormula(MagicFormula),
    /// Regularized Coulomb friction on the slip velocity, as rigid-contact simulators (Gazebo,
    /// Isaac Sim) produce: F = −μ F_z v_s / max(|v_s|, v_ε).
    Coulomb {
        /// Regularization speed v_ε [m/s].
        slip_speed: f64,
    },
}

/// Magic Formula coefficients (dimensionless, ISO signs; CommonRoad's set by default).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(missing_docs)]
pub struct MagicFormula {
    /// Nominal load F_z0 [N] of the load-dependency terms.
    pub fz0: f64,
    pub p_cx1: f64,
    pub p_dx1: f64,
    pub p_dx2: f64,
    pub p_dx3: f64,
    pub p_ex1: f64,
    pub p_kx1: f64,
    pub p_hx1: f64,
    pub p_vx1: f64,
    pub r_bx1: f64,
    pub r_bx2: f64,
    pub r_cx1: f64,
    pub r_ex1: f64,
    pub r_hx1: f64,
    pub p_cy1: f64,
    pub p_dy1: f64,
    pub p_dy2: f64,
    pub p_dy3: f64,
    pub p_ey1: f64,
    /// Cornering stiffness factor (negative in ISO: F_y opposes the slip).
    pub p_ky1: f64,
    /// Load at the cornering-stiffness peak as a multiple of F_z0; `None` makes K_y = p_ky1·F_z
    /// (CommonRoad's simplification, linear in load).
    pub p_ky2: Option<f64>,
    pub p_hy1: f64,
    pub p_hy3: f64,
    pub p_vy1: f64,
    pub p_vy3: f64,
    pub r_by1: f64,
    pub r_by2: f64,
    pub r_by3: f64,
    pub r_cy1: f64,
    pub r_ey1: f64,
    pub r_hy1: f64,
    pub r_vy1: f64,
    pub r_vy3: f64,
    pub r_vy4: f64,
    pub r_vy5: f64,
    pub r_vy6: f64,
}

impl MagicFormula {
    /// CommonRoad's tyre set (`parameters_tire.yaml`, from the ADAMS handbook), load terms off.
    pub fn commonroad() -> Self {
        MagicFormula {
            fz0: 4000.0,
            p_cx1: 1.6411,
            p_dx1: 1.1739,
            p_dx2: 0.0,
            p_dx3: 0.0,
            p_ex1: 0.46403,
            p_kx1: 22.303,
            p_hx1: 0.0012297,
            p_vx1: -8.8098e-6,
            r_bx1: 13.276,
            r_bx2: -13.778,
            r_cx1: 1.2568,
            r_ex1: 0.65225,
            r_hx1: 0.0050722,
            p_cy1: 1.3507,
            p_dy1: 1.0489,
            p_dy2: 0.0,
            p_dy3: -2.8821,
            p_ey1: -0.0074722,
            p_ky1: -21.92,
            p_ky2: None,
            p_hy1: 0.0026747,
            p_hy3: 0.031415,
            p_vy1: 0.037318,
            p_vy3: -0.32931,
            r_by1: 7.1433,
            r_by2: 9.1916,
            r_by3: -0.027856,
            r_cy1: 1.0719,
            r_ey1: -0.27572,
            r_hy1: 5.7448e-6,
            r_vy1: -0.027825,
            r_vy3: -0.27568,
            r_vy4: 12.12,
            r_vy5: 1.9,
            r_vy6: -10.704,
        }
    }

    /// This set with the offset terms zeroed (p_Hx1, p_Vx1, p_Hy1, p_Hy3, p_Vy1, p_Vy3, r_Hx1,
    /// r_Hy1, r_Vy1, r_Vy3): a symmetric tyre, so straight running is straight — the tyre of
    /// the CommonRoad validation data.
    pub fn symmetric(&self) -> Self {
        MagicFormula {
            p_hx1: 0.0,
            p_vx1: 0.0,
            p_hy1: 0.0,
            p_hy3: 0.0,
            p_vy1: 0.0,
            p_vy3: 0.0,
            r_hx1: 0.0,
            r_hy1: 0.0,
            r_vy1: 0.0,
            r_vy3: 0.0,
            ..self.clone()
        }
    }

    /// The CommonRoad set with a load-dependent (degressive) cornering stiffness around `fz0`:
    /// K_y = p_ky1·F_z0·sin(2 atan(F_z/(p_ky2 F_z0))), scaled so K_y(F_z0) = 21.92·F_z0 as in
    /// CommonRoad. Degressive stiffness is what makes lateral load transfer reduce an axle's grip.
    /// The conicity/ply-steer offsets p_hy1, p_vy1 (which CommonRoad switches on with sign(γ) at
    /// any camber, a 3.7 % lateral force jump) are removed; camber thrust p_vy3·γ stays.
    pub fn commonroad_load_dependent(fz0: f64) -> Self {
        let p_ky2 = 1.6;
        let scale = (2.0 * (1.0f64 / p_ky2).atan()).sin();
        MagicFormula {
            fz0,
            p_ky1: -21.92 / scale,
            p_ky2: Some(p_ky2),
            p_hy1: 0.0,
            p_vy1: 0.0,
            ..Self::commonroad()
        }
    }
}

/// Tyre and wheel.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TireParams {
    /// Unloaded radius R₀ [m].
    pub radius: f64,
    /// Section width [m] (lateral slices of the envelope contact).
    pub width: f64,
    /// Vertical stiffness k_t [N/m].
    pub vertical_stiffness: f64,
    /// Vertical damping c_t [N s/m].
    pub vertical_damping: f64,
    /// Spin inertia of one wheel (with the brake disc, hub) I_w [kg m²].
    pub spin_inertia: f64,
    /// Longitudinal relaxation length σ_κ [m].
    pub relaxation_longitudinal: f64,
    /// Lateral relaxation length σ_α [m].
    pub relaxation_lateral: f64,
    /// Rolling-resistance coefficient q_sy1 (moment −F_z R₀ q_sy1).
    pub rolling_resistance: f64,
    /// Low-speed damping c_ld [N s/m] of the slip velocities, faded out above `low_speed`.
    pub low_speed_damping: f64,
    /// Speed [m/s] below which the low-speed damping acts (linear fade to 0 at this speed).
    pub low_speed: f64,
    /// Force model.
    pub model: TireModel,
}

/// Steering actuator and the paper's steering-wheel action.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Steering {
    /// Steering-wheel angle per road-wheel angle. The action δ of the paper is the steering-wheel
    /// angle; the actuator receives δ / ratio. For the 1:5 robot this is a virtual steering wheel
    /// with the Defender's range, so the paper's sampling variances keep their meaning.
    pub ratio: f64,
    /// Maximum mean road-wheel angle [rad].
    pub max_angle: f64,
    /// Maximum road-wheel angle rate [rad/s].
    pub max_rate: f64,
    /// First-order lag of the actuator τ_δ [s].
    pub time_constant: f64,
    /// Ackermann factor A ∈ [0, 1]: cot δ_o − cot δ_i = A·T/L.
    pub ackermann: f64,
}

/// Which wheels are driven.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Drive {
    /// Front wheels.
    Front,
    /// Rear wheels.
    Rear,
    /// All four (open centre and axle differentials).
    All,
}

/// Engine or motor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Powertrain {
    /// Combustion engine with a torque map and an automated gearbox.
    Engine(Engine),
    /// A DC motor with a fixed reduction (the 1:5 robot).
    Motor(DcMotor),
    /// A torque source of the validation mode: throttle 1 gives `max_accel`·m of drive force
    /// at the driven wheels, with no engine or gears (CommonRoad's vehicles). Under
    /// [`crate::Action::CommonRoad`] the commanded acceleration a passes CommonRoad's
    /// `acceleration_constraints` first: |a| ≤ `max_accel`, and above `switch_speed` v_S the
    /// drive acceleration is limited to `max_accel`·v_S/v; none at or beyond the speed range.
    Direct {
        /// Drive force per vehicle mass at full throttle, and CommonRoad's a_max [m/s²].
        max_accel: f64,
        /// Driven wheels.
        drive: Drive,
        /// CommonRoad's switching speed v_S [m/s] (None: no constant-power limit).
        #[serde(default)]
        switch_speed: Option<f64>,
        /// CommonRoad's (v_min, v_max) [m/s]: no acceleration beyond them (None: no limit).
        #[serde(default)]
        speed_range: Option<[f64; 2]>,
        /// First-order lag of the drive torque [s]; 0 applies the command at once (CommonRoad).
        #[serde(default = "default_drive_lag")]
        drive_lag: f64,
    },
}

/// CommonRoad's a_max of vehicles 1–3 (`longitudinal.a_max`) [m/s²].
pub const COMMONROAD_MAX_ACCEL: f64 = 11.5;

/// The sprung body's yaw inertia about its own CG that makes the model's whole-vehicle yaw
/// inertia CommonRoad's I_z: I_z less the sprung mass's offset from the total CG, the axles as
/// point masses at their distances from it, and the yaw inertia the model gives each beam axle
/// (its roll inertia I_u).
#[allow(clippy::too_many_arguments)]
fn commonroad_sprung_yaw_inertia(
    iz: f64,
    ms: f64,
    muf: f64,
    mur: f64,
    a: f64,
    b: f64,
    iuf: f64,
    iur: f64,
) -> f64 {
    let l = a + b;
    let m = ms + muf + mur;
    // Total CG behind the front axle; the sprung CG is at a.
    let x = (ms * a + mur * l) / m;
    iz - ms * (a - x).powi(2) - muf * x * x - mur * (l - x).powi(2) - iuf - iur
}

/// The drive-torque lag of [`Powertrain::Direct`] when a file gives none [s].
fn default_drive_lag() -> f64 {
    0.01
}

/// A combustion engine with an automated manual gearbox.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Engine {
    /// Full-load torque map: (rpm, N m), increasing rpm.
    pub full_load: Vec<(f64, f64)>,
    /// Drag torque at closed throttle: (rpm, N m ≤ 0).
    pub drag: Vec<(f64, f64)>,
    /// Idle speed [rpm]; the engine never turns slower (clutch slip below it).
    pub idle_rpm: f64,
    /// Rev limiter [rpm].
    pub max_rpm: f64,
    /// Torque build-up lag τ_e [s].
    pub time_constant: f64,
    /// Engine rotating inertia [kg m²].
    pub inertia: f64,
    /// Gear ratios, first to top.
    pub gears: Vec<f64>,
    /// Transfer-box ratio.
    pub transfer: f64,
    /// Axle (final drive) ratio.
    pub final_drive: f64,
    /// Driveline efficiency η.
    pub efficiency: f64,
    /// Driven wheels.
    pub drive: Drive,
    /// Upshift engine speed at light throttle [rpm].
    pub upshift_rpm_light: f64,
    /// Upshift engine speed at full throttle [rpm].
    pub upshift_rpm_full: f64,
    /// Downshift engine speed [rpm].
    pub downshift_rpm: f64,
    /// Minimum time in a gear between shifts [s].
    pub shift_dwell: f64,
    /// Torque interruption during a shift [s].
    pub shift_time: f64,
}

/// A brushed DC motor: T = throttle · T_stall · (1 − ω/ω₀), at the driven wheels.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DcMotor {
    /// Total stall torque at the wheels [N m].
    pub stall_torque: f64,
    /// No-load wheel speed ω₀ [rad/s].
    pub no_load_speed: f64,
    /// Motor inertia reflected to the driven wheels, in total [kg m²].
    pub reflected_inertia: f64,
    /// Driven wheels.
    pub drive: Drive,
}

/// Brakes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Brakes {
    /// Total brake torque of all four wheels at full pedal [N m].
    pub max_torque: f64,
    /// Fraction of it on the front axle.
    pub front_share: f64,
    /// Pressure build-up lag τ_b [s]; 0 applies the pedal at once (CommonRoad).
    pub time_constant: f64,
}

/// Aerodynamic drag F = ½ ρ C_dA |v| v.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Aero {
    /// Drag area C_d·A [m²].
    pub drag_area: f64,
    /// Air density ρ [kg/m³].
    pub air_density: f64,
}

/// The paper's low-level PI speed loop: throttle (K_p, K_i) = (0.35, 1.0), brake (0.18, 0.3),
/// at 100 Hz.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpeedControl {
    /// Throttle proportional gain [1/(m/s)].
    pub throttle_kp: f64,
    /// Throttle integral gain [1/m].
    pub throttle_ki: f64,
    /// Brake proportional gain.
    pub brake_kp: f64,
    /// Brake integral gain.
    pub brake_ki: f64,
    /// Speed error [m/s] below which (overspeed) the throttle branch stays active, so small
    /// overshoots coast instead of braking. [est] 0.05 m/s.
    pub deadband: f64,
    /// Loop period [s]: 0.01 (100 Hz).
    pub period: f64,
}

impl SpeedControl {
    /// The paper's gains.
    pub fn paper() -> Self {
        SpeedControl {
            throttle_kp: 0.35,
            throttle_ki: 1.0,
            brake_kp: 0.18,
            brake_ki: 0.3,
            deadband: 0.05,
            period: 0.01,
        }
    }
}

impl VehicleParams {
    /// Land Rover Defender 110 (2.2 TDCi, MT82 6-speed, LT230 1.21, axle 3.54, 235/85 R16),
    /// the paper's vehicle: total 2300 kg (kerb 2111 kg with driver and sensors), wheelbase
    /// 2.794 m, tracks 1.486 m, body 4.64 × 1.79 × 2.08 m; the values marked [est] below are
    /// estimates.
    pub fn defender110() -> Self {
        // Totals: 2300 kg, CG 1.35 m behind the front axle (51.7 % front), 0.85 m high; axles
        // 200/190 kg at the wheel centres. The sprung mass's CG follows from them.
        let (m, a, h, muf, mur, l, r) = (2300.0, 1.35, 0.85, 200.0, 190.0, 2.794, 0.403);
        let ms = m - muf - mur;
        VehicleParams {
            name: "defender110".into(),
            mass: MassParams {
                sprung: ms,
                unsprung_front: muf,
                unsprung_rear: mur,
                sprung_inertia: [900.0, 3900.0, 4300.0],
                axle_roll_inertia_front: 110.0,
                axle_roll_inertia_rear: 105.0,
            },
            geometry: Geometry {
                wheelbase: l,
                sprung_cg_to_front: (m * a - mur * l) / ms,
                sprung_cg_height: (m * h - (muf + mur) * r) / ms,
                track_front: 1.486,
                track_rear: 1.486,
                body_length: 4.64,
                body_width: 1.79,
                body_height: 2.08,
                ground_clearance: 0.31,
                front_overhang: 0.83,
            },
            suspension: Suspension {
                kind: SuspensionKind::BeamAxle,
                spring_front: 28_000.0,
                spring_rear: 35_000.0,
                damper_front: 2200.0,
                damper_rear: 2400.0,
                spring_track: 1.0,
                travel: 0.12,
                stop_stiffness_factor: 10.0,
                stop_ramp: 0.03,
                roll_center_front: 0.45,
                roll_center_rear: 0.55,
                // [est] anti-roll bars: without them the soft coil springs give ≈ 0.35 rad of
                // body roll per g, far more than a Defender shows.
                anti_roll_front: 30_000.0,
                anti_roll_rear: 25_000.0,
                camber_gain: 0.0,
            },
            tire: TireParams {
                radius: 0.403,
                width: 0.235,
                vertical_stiffness: 3.0e5,
                vertical_damping: 500.0,
                spin_inertia: 3.0,
                relaxation_longitudinal: 0.3,
                relaxation_lateral: 0.5,
                rolling_resistance: 0.015,
                low_speed_damping: 4000.0,
                low_speed: 1.5,
                model: TireModel::MagicFormula(MagicFormula::commonroad_load_dependent(5600.0)),
            },
            steering: Steering {
                ratio: 17.0,
                max_angle: 0.52,
                max_rate: 0.6,
                time_constant: 0.1,
                ackermann: 1.0,
            },
            powertrain: Powertrain::Engine(Engine {
                full_load: vec![
                    (800.0, 180.0),
                    (1000.0, 220.0),
                    (1500.0, 300.0),
                    (2000.0, 360.0),
                    (2750.0, 360.0),
                    (3000.0, 330.0),
                    (3500.0, 245.0),
                    (4000.0, 190.0),
                    (4200.0, 0.0),
                ],
                drag: vec![(800.0, -20.0), (2000.0, -30.0), (4200.0, -45.0)],
                idle_rpm: 800.0,
                max_rpm: 4200.0,
                time_constant: 0.2,
                inertia: 0.4,
                gears: vec![5.443, 2.839, 1.721, 1.223, 1.0, 0.742],
                transfer: 1.21,
                final_drive: 3.54,
                efficiency: 0.9,
                drive: Drive::All,
                upshift_rpm_light: 2600.0,
                upshift_rpm_full: 3400.0,
                downshift_rpm: 1300.0,
                shift_dwell: 1.0,
                shift_time: 0.4,
            }),
            brakes: Brakes {
                max_torque: 9000.0,
                front_share: 0.62,
                time_constant: 0.08,
            },
            aero: Aero {
                drag_area: 2.0,
                air_density: 1.2,
            },
            speed_control: SpeedControl::paper(),
            step: 1e-3,
        }
    }

    /// A 1:5 AutoRally-like robot: 21.8 kg, L = 0.57 m, independent corners, DC motor driving the
    /// rear wheels.
    pub fn autorally() -> Self {
        let (m, a, h, mu, l, r) = (21.76, 0.34, 0.12, 0.9, 0.57, 0.095);
        let ms = m - 4.0 * mu;
        VehicleParams {
            name: "autorally".into(),
            mass: MassParams {
                sprung: ms,
                unsprung_front: 2.0 * mu,
                unsprung_rear: 2.0 * mu,
                sprung_inertia: [0.25, 1.1, 1.124],
                axle_roll_inertia_front: 0.0,
                axle_roll_inertia_rear: 0.0,
            },
            geometry: Geometry {
                wheelbase: l,
                sprung_cg_to_front: (m * a - 2.0 * mu * l) / ms,
                sprung_cg_height: (m * h - 4.0 * mu * r) / ms,
                track_front: 0.40,
                track_rear: 0.40,
                body_length: 0.90,
                body_width: 0.25,
                body_height: 0.30,
                ground_clearance: 0.05,
                front_overhang: 0.15,
            },
            suspension: Suspension {
                kind: SuspensionKind::Independent,
                spring_front: 3152.0,
                spring_rear: 4235.0,
                damper_front: 88.0,
                damper_rear: 88.0,
                spring_track: 0.40,
                travel: 0.05,
                stop_stiffness_factor: 10.0,
                stop_ramp: 0.01,
                roll_center_front: 0.0,
                roll_center_rear: 0.0,
                anti_roll_front: 0.0,
                anti_roll_rear: 0.0,
                camber_gain: 0.0,
            },
            tire: TireParams {
                radius: r,
                width: 0.075,
                vertical_stiffness: 1.0e4,
                vertical_damping: 20.0,
                spin_inertia: 0.0038,
                relaxation_longitudinal: 0.05,
                relaxation_lateral: 0.05,
                rolling_resistance: 0.015,
                low_speed_damping: 40.0,
                low_speed: 0.5,
                model: TireModel::MagicFormula(MagicFormula::commonroad_load_dependent(53.0)),
            },
            steering: Steering {
                // A virtual steering wheel with the Defender's range: ±8.84 rad ↔ ±0.3665 rad.
                ratio: 0.52 * 17.0 / 0.3665,
                max_angle: 0.3665,
                max_rate: 8.06,
                time_constant: 0.03,
                ackermann: 1.0,
            },
            powertrain: Powertrain::Motor(DcMotor {
                // [est] 7 N m at the rear wheels (≈ 3.4 m/s² on 21.8 kg): the identified 8 N m per
                // wheel joint spins the rear tyres at μ = 0.7, and the paper's unchanged PI gains
                // run the motor at full throttle from standstill.
                stall_torque: 7.0,
                no_load_speed: 282.0,
                reflected_inertia: 0.0373,
                drive: Drive::Rear,
            }),
            brakes: Brakes {
                max_torque: 12.0,
                front_share: 0.6,
                time_constant: 0.03,
            },
            aero: Aero {
                drag_area: 0.05,
                air_density: 1.2,
            },
            speed_control: SpeedControl::paper(),
            step: 5e-4,
        }
    }

    /// CommonRoad's vehicle `id` (1: Ford Escort, 2: BMW 320i, 3: VW Vanagon) with the values of
    /// its `parameters_vehicle{id}.yaml`: masses, sprung CG position and height, inertias, track
    /// widths, suspension spring and damper rates per side, auxiliary roll stiffness (CommonRoad's
    /// negative K_ts as a positive anti-roll stiffness), tyre stiffness and radius, wheel inertia,
    /// brake split, front/rear drive split, steering limits, camber gains, roll axes at ground
    /// level. The longitudinal input is a direct drive force (CommonRoad's acceleration input).
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for an id other than 1, 2 or 3.
    pub fn commonroad(id: u8) -> Result<Self, SimError> {
        // (name, m_s, m_uf, m_ur, a, b, I_phi, I_y, I_z, K_sf, K_sdf, K_sr, K_sdr, T_f, T_r,
        //  K_tsf, K_tsr, K_zt, h_s, I_uf, I_ur, T_sb, T_se, D_f, D_r, δ_max, length, width, v_max),
        // and the longitudinal constraints (v_switch, v_min) of the same files.
        #[rustfmt::skip]
        let v: (&str, [f64; 28]) = match id {
            1 => ("commonroad1_ford_escort", [
                1094.542720290477, 65.67256321742863, 65.67256321742863, 0.88392,
                1.50876, 244.04723069965206, 1342.2597688480864, 1538.8533713561394,
                21898.332429625985, 1459.3902937206362, 21898.332429625985, 1459.3902937206362,
                1.389888, 1.423416, -12880.270509148304, 0.0,
                189785.5477234252, 0.59436, 32.53963075995361, 32.53963075995361,
                0.76, 1.0, -0.6233595800524934, -0.20997375328083986,
                0.91, 4.298, 1.674, 45.8,
            ]),
            2 => ("commonroad2_bmw_320i", [
                965.7108098804363, 63.7921826056784, 63.7921826056784, 1.1561957064,
                1.4227170936, 207.26524557936952, 1565.8178787125541, 1791.5995300122856,
                24453.137879749014, 1786.2441002440723, 19635.504745231297, 1649.0833034887382,
                1.38684, 1.36398, -6914.881688272133, -2643.6009520155308,
                158294.1398119115, 0.61373004, 30.673279563178017, 29.670408143156248,
                0.66, 0.0, -0.39370078740157477, -0.905511811023622,
                1.066, 4.508, 1.61, 50.8,
            ]),
            3 => ("commonroad3_vw_vanagon", [
                1316.6086552490374, 81.14428941630796, 81.14428941630796, 1.1507916024,
                1.3211363976000001, 479.88430581318335, 2204.322715845899, 2473.1176915564442,
                33577.44305875984, 2405.564099800005, 39125.020607598424, 2769.727219182409,
                1.574292, 1.5438120000000002, -33948.217142834066, -7731.374238208578,
                212641.56722464017, 0.804490644, 50.276902138127426, 48.34891545742069,
                0.64, 0.0, -0.32808398950131235, -0.32808398950131235,
                1.023, 4.569, 1.844, 41.7,
            ]),
            _ => {
                return Err(SimError::InvalidParameter {
                    field: "commonroad id".into(),
                    problem: format!("{id} is not one of CommonRoad's vehicles 1, 2, 3"),
                });
            }
        };
        let (name, p) = v;
        let [
            ms,
            muf,
            mur,
            a,
            b,
            ix,
            iy,
            iz,
            ksf,
            kdf,
            ksr,
            kdr,
            tf,
            tr,
            ktsf,
            ktsr,
            kzt,
            hs,
            iuf,
            iur,
            tsb,
            tse,
            df,
            _dr,
            dmax,
            len,
            wid,
            vmax,
        ] = p;
        let (v_switch, v_min) = match id {
            1 => (4.755, -13.9),
            2 => (7.319, -13.6),
            _ => (7.824, -11.2),
        };
        let mut v = Self::defender110();
        v.name = name.into();
        v.mass = MassParams {
            sprung: ms,
            unsprung_front: muf,
            unsprung_rear: mur,
            sprung_inertia: [
                ix,
                iy,
                commonroad_sprung_yaw_inertia(iz, ms, muf, mur, a, b, iuf, iur),
            ],
            axle_roll_inertia_front: iuf,
            axle_roll_inertia_rear: iur,
        };
        v.geometry = Geometry {
            wheelbase: a + b,
            sprung_cg_to_front: a,
            sprung_cg_height: hs,
            track_front: tf,
            track_rear: tr,
            body_length: len,
            body_width: wid,
            body_height: 1.4,
            ground_clearance: 0.15,
            front_overhang: 0.5 * (len - a - b),
        };
        v.suspension = Suspension {
            kind: SuspensionKind::BeamAxle,
            spring_front: ksf,
            spring_rear: ksr,
            damper_front: kdf,
            damper_rear: kdr,
            spring_track: 0.5 * (tf + tr),
            travel: 0.1,
            stop_stiffness_factor: 10.0,
            stop_ramp: 0.03,
            roll_center_front: 0.0,
            roll_center_rear: 0.0,
            anti_roll_front: -ktsf,
            anti_roll_rear: -ktsr,
            camber_gain: df,
        };
        v.tire = TireParams {
            radius: 0.344,
            width: 0.2,
            vertical_stiffness: kzt,
            vertical_damping: 200.0,
            spin_inertia: 1.7,
            // Quasi-static slip, as CommonRoad's algebraic slip.
            relaxation_longitudinal: 0.02,
            relaxation_lateral: 0.02,
            rolling_resistance: 0.0,
            low_speed_damping: 2000.0,
            low_speed: 1.0,
            model: TireModel::MagicFormula(MagicFormula::commonroad()),
        };
        v.steering = Steering {
            ratio: 1.0,
            max_angle: dmax,
            max_rate: 0.4,
            time_constant: 0.02,
            ackermann: 0.0,
        };
        let drive = if tse >= 1.0 {
            Drive::Front
        } else if tse <= 0.0 {
            Drive::Rear
        } else {
            Drive::All
        };
        let a_max = COMMONROAD_MAX_ACCEL;
        v.powertrain = Powertrain::Direct {
            max_accel: a_max,
            drive,
            switch_speed: Some(v_switch),
            speed_range: Some([v_min, vmax]),
            drive_lag: 0.01,
        };
        // CommonRoad brakes with T_B = m R_w |a| (split T_sb front): full pedal is a_max.
        v.brakes = Brakes {
            max_torque: (ms + muf + mur) * a_max * 0.344,
            front_share: tsb,
            time_constant: 0.02,
        };
        v.aero = Aero {
            drag_area: 0.0,
            air_density: 1.2,
        };
        Ok(v)
    }

    /// These parameters with a symmetric Magic-Formula tyre ([`MagicFormula::symmetric`]; other
    /// tyre models are left as they are).
    pub fn with_symmetric_tire(mut self) -> Self {
        if let TireModel::MagicFormula(mf) = &self.tire.model {
            self.tire.model = TireModel::MagicFormula(mf.symmetric());
        }
        self
    }

    /// These parameters with the actuator lags of a [`Powertrain::Direct`] drive removed: the
    /// drive torque and the brakes follow their commands at once, as CommonRoad's inputs do
    /// (other powertrains keep their lags; the steering actuator keeps its own).
    pub fn without_actuator_lags(mut self) -> Self {
        if let Powertrain::Direct { drive_lag, .. } = &mut self.powertrain {
            *drive_lag = 0.0;
            self.brakes.time_constant = 0.0;
        }
        self
    }

    /// The 1:5 robot with regularized Coulomb tyre contact (v_ε = 0.05 m/s) in place of the Magic
    /// Formula: what rigid-contact simulators such as Gazebo/ODE do at a wheel.
    pub fn autorally_coulomb() -> Self {
        let mut p = Self::autorally();
        p.name = "autorally-coulomb".into();
        p.tire.model = TireModel::Coulomb { slip_speed: 0.05 };
        p
    }

    /// A preset by name: `defender110`, `autorally`, `autorally-coulomb`, `commonroad1` …
    /// `commonroad3`.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] naming the unknown preset.
    pub fn preset(name: &str) -> Result<Self, SimError> {
        match name {
            "defender110" => Ok(Self::defender110()),
            "autorally" => Ok(Self::autorally()),
            "autorally-coulomb" => Ok(Self::autorally_coulomb()),
            "commonroad1" => Self::commonroad(1),
            "commonroad2" => Self::commonroad(2),
            "commonroad3" => Self::commonroad(3),
            _ => Err(SimError::InvalidParameter {
                field: "preset".into(),
                problem: format!(
                    "unknown vehicle `{name}` (known: defender110, autorally, autorally-coulomb, commonroad1..3)"
                ),
            }),
        }
    }

    /// Parses and validates a JSON parameter file.
    ///
    /// # Errors
    /// [`SimError::ParameterFile`] if the JSON does not parse into the schema,
    /// [`SimError::InvalidParameter`] naming the first bad field.
    pub fn from_json(text: &str) -> Result<Self, SimError> {
        let p: VehicleParams =
            serde_json::from_str(text).map_err(|e| SimError::ParameterFile(e.to_string()))?;
        p.validate()?;
        Ok(p)
    }

    /// Total mass [kg].
    pub fn total_mass(&self) -> f64 {
        self.mass.sprung + self.mass.unsprung_front + self.mass.unsprung_rear
    }

    /// Whole-vehicle CG at rest: (distance behind the front axle, height above ground).
    pub fn total_cg(&self) -> (f64, f64) {
        let m = &self.mass;
        let g = &self.geometry;
        let r = self.tire.radius;
        let x = (m.sprung * g.sprung_cg_to_front + m.unsprung_rear * g.wheelbase) / self.total_mass();
        let z =
            (m.sprung * g.sprung_cg_height + (m.unsprung_front + m.unsprung_rear) * r) / self.total_mass();
        (x, z)
    }

    /// Checks every value: positive masses and lengths, a CG between the axles and above the
    /// wheel centres, consistent body dimensions, sane controller and integration settings.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |field: &str, problem: &str| {
            Err(SimError::InvalidParameter {
                field: field.to_string(),
                problem: problem.to_string(),
            })
        };
        let pos = |field: &str, v: f64| -> Result<(), SimError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                bad(field, &format!("must be positive, got {v}"))
            }
        };
        let nonneg = |field: &str, v: f64| -> Result<(), SimError> {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                bad(field, &format!("must be ≥ 0, got {v}"))
            }
        };
        let m = &self.mass;
        pos("mass.sprung", m.sprung)?;
        pos("mass.unsprung_front", m.unsprung_front)?;
        pos("mass.unsprung_rear", m.unsprung_rear)?;
        for (i, &v) in m.sprung_inertia.iter().enumerate() {
            pos(
                [
                    "mass.sprung_inertia[0]",
                    "mass.sprung_inertia[1]",
                    "mass.sprung_inertia[2]",
                ][i],
                v,
            )?;
        }
        let g = &self.geometry;
        pos("geometry.wheelbase", g.wheelbase)?;
        pos("geometry.track_front", g.track_front)?;
        pos("geometry.track_rear", g.track_rear)?;
        pos("geometry.body_length", g.body_length)?;
        pos("geometry.body_width", g.body_width)?;
        if !(g.sprung_cg_to_front > 0.0 && g.sprung_cg_to_front < g.wheelbase) {
            return bad(
                "geometry.sprung_cg_to_front",
                "must lie strictly between the axles (0 < a < wheelbase)",
            );
        }
        if g.sprung_cg_height <= self.tire.radius || g.sprung_cg_height.is_nan() {
            return bad(
                "geometry.sprung_cg_height",
                "must be above the wheel centres (> tire.radius)",
            );
        }
        if !(g.ground_clearance > 0.0 && g.ground_clearance < g.body_height) {
            return bad(
                "geometry.ground_clearance",
                "must be positive and below geometry.body_height",
            );
        }
        if g.body_length < g.wheelbase {
            return bad("geometry.body_length", "must be at least the wheelbase");
        }
        if !(g.front_overhang >= 0.0 && g.front_overhang + g.wheelbase <= g.body_length + 1e-9) {
            return bad(
                "geometry.front_overhang",
                "must be ≥ 0 and fit the body length with the wheelbase",
            );
        }
        let s = &self.suspension;
        pos("suspension.spring_front", s.spring_front)?;
        pos("suspension.spring_rear", s.spring_rear)?;
        nonneg("suspension.damper_front", s.damper_front)?;
        nonneg("suspension.damper_rear", s.damper_rear)?;
        pos("suspension.travel", s.travel)?;
        pos("suspension.stop_ramp", s.stop_ramp)?;
        nonneg("suspension.stop_stiffness_factor", s.stop_stiffness_factor)?;
        if s.kind == SuspensionKind::BeamAxle {
            pos("suspension.spring_track", s.spring_track)?;
            pos("mass.axle_roll_inertia_front", m.axle_roll_inertia_front)?;
            pos("mass.axle_roll_inertia_rear", m.axle_roll_inertia_rear)?;
            if s.roll_center_front < 0.0 || s.roll_center_front >= g.sprung_cg_height {
                return bad(
                    "suspension.roll_center_front",
                    "must be between the ground and the sprung CG",
                );
            }
            if s.roll_center_rear < 0.0 || s.roll_center_rear >= g.sprung_cg_height {
                return bad(
                    "suspension.roll_center_rear",
                    "must be between the ground and the sprung CG",
                );
            }
        }
        let t = &self.tire;
        pos("tire.radius", t.radius)?;
        pos("tire.width", t.width)?;
        pos("tire.vertical_stiffness", t.vertical_stiffness)?;
        nonneg("tire.vertical_damping", t.vertical_damping)?;
        pos("tire.spin_inertia", t.spin_inertia)?;
        pos("tire.relaxation_longitudinal", t.relaxation_longitudinal)?;
        pos("tire.relaxation_lateral", t.relaxation_lateral)?;
        nonneg("tire.rolling_resistance", t.rolling_resistance)?;
        nonneg("tire.low_speed_damping", t.low_speed_damping)?;
        pos("tire.low_speed", t.low_speed)?;
        match &t.model {
            TireModel::MagicFormula(mf) => {
                pos("tire.model.fz0", mf.fz0)?;
                for (f, v) in [
                    ("tire.model.p_cx1", mf.p_cx1),
                    ("tire.model.p_cy1", mf.p_cy1),
                    ("tire.model.r_cx1", mf.r_cx1),
                    ("tire.model.r_cy1", mf.r_cy1),
                    ("tire.model.r_vy5", mf.r_vy5),
                ] {
                    if !(v > 0.0 && v <= 2.0) {
                        return bad(f, "shape factors must be in (0, 2]");
                    }
                }
            }
            TireModel::Coulomb { slip_speed } => pos("tire.model.slip_speed", *slip_speed)?,
        }
        let st = &self.steering;
        pos("steering.ratio", st.ratio)?;
        pos("steering.max_angle", st.max_angle)?;
        pos("steering.max_rate", st.max_rate)?;
        pos("steering.time_constant", st.time_constant)?;
        if !(0.0..=1.0).contains(&st.ackermann) {
            return bad("steering.ackermann", "must be in [0, 1]");
        }
        match &self.powertrain {
            Powertrain::Engine(e) => {
                if e.full_load.len() < 2 || e.full_load.windows(2).any(|w| w[1].0 <= w[0].0) {
                    return bad(
                        "powertrain.full_load",
                        "needs at least two points with increasing rpm",
                    );
                }
                if e.drag.is_empty() || e.drag.windows(2).any(|w| w[1].0 <= w[0].0) {
                    return bad("powertrain.drag", "needs points with increasing rpm");
                }
                if e.gears.is_empty() || e.gears.iter().any(|&r| r <= 0.0 || r.is_nan()) {
                    return bad("powertrain.gears", "needs positive ratios");
                }
                pos("powertrain.idle_rpm", e.idle_rpm)?;
                if e.max_rpm <= e.idle_rpm {
                    return bad("powertrain.max_rpm", "must exceed idle_rpm");
                }
                pos("powertrain.transfer", e.transfer)?;
                pos("powertrain.final_drive", e.final_drive)?;
                if !(e.efficiency > 0.0 && e.efficiency <= 1.0) {
                    return bad("powertrain.efficiency", "must be in (0, 1]");
                }
                pos("powertrain.time_constant", e.time_constant)?;
                pos("powertrain.inertia", e.inertia)?;
                if !(e.downshift_rpm < e.upshift_rpm_light && e.upshift_rpm_light <= e.upshift_rpm_full) {
                    return bad(
                        "powertrain.downshift_rpm",
                        "shift speeds must satisfy downshift < upshift_light ≤ upshift_full",
                    );
                }
                nonneg("powertrain.shift_time", e.shift_time)?;
                nonneg("powertrain.shift_dwell", e.shift_dwell)?;
            }
            Powertrain::Motor(mo) => {
                pos("powertrain.stall_torque", mo.stall_torque)?;
                pos("powertrain.no_load_speed", mo.no_load_speed)?;
                nonneg("powertrain.reflected_inertia", mo.reflected_inertia)?;
            }
            Powertrain::Direct {
                max_accel,
                switch_speed,
                speed_range,
                drive_lag,
                ..
            } => {
                pos("powertrain.max_accel", *max_accel)?;
                nonneg("powertrain.drive_lag", *drive_lag)?;
                if let Some(v) = switch_speed {
                    pos("powertrain.switch_speed", *v)?;
                }
                if speed_range.is_some_and(|[lo, hi]| lo.partial_cmp(&hi) != Some(std::cmp::Ordering::Less)) {
                    return bad("powertrain.speed_range", "needs v_min < v_max");
                }
            }
        }
        let b = &self.brakes;
        nonneg("brakes.max_torque", b.max_torque)?;
        if !(0.0..=1.0).contains(&b.front_share) {
            return bad("brakes.front_share", "must be in [0, 1]");
        }
        nonneg("brakes.time_constant", b.time_constant)?;
        nonneg("aero.drag_area", self.aero.drag_area)?;
        nonneg("aero.air_density", self.aero.air_density)?;
        let sc = &self.speed_control;
        for (f, v) in [
            ("speed_control.throttle_kp", sc.throttle_kp),
            ("speed_control.throttle_ki", sc.throttle_ki),
            ("speed_control.brake_kp", sc.brake_kp),
            ("speed_control.brake_ki", sc.brake_ki),
            ("speed_control.deadband", sc.deadband),
        ] {
            nonneg(f, v)?;
        }
        pos("speed_control.period", sc.period)?;
        if !(self.step > 0.0 && self.step <= 2e-3) {
            return bad("step", "must be in (0, 2 ms]");
        }
        let ratio = sc.period / self.step;
        if (ratio - ratio.round()).abs() > 1e-9 {
            return bad("step", "must divide speed_control.period into whole steps");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate() {
        for name in [
            "defender110",
            "autorally",
            "commonroad1",
            "commonroad2",
            "commonroad3",
        ] {
            VehicleParams::preset(name)
                .unwrap()
                .validate()
                .unwrap_or_else(|e| panic!("{name}: {e}"));
        }
    }

    #[test]
    fn defender_totals_are_as_specified() {
        let p = VehicleParams::defender110();
        let (a, h) = p.total_cg();
        assert!((p.total_mass() - 2300.0).abs() < 1e-9);
        assert!((a - 1.35).abs() < 1e-9 && (h - 0.85).abs() < 1e-9);
    }

    #[test]
    fn json_round_trip_and_bad_fields() {
        let p = VehicleParams::defender110();
        let json = serde_json::to_string(&p).unwrap();
        assert_eq!(VehicleParams::from_json(&json).unwrap(), p);
        let mut bad = p.clone();
        bad.mass.sprung = -5.0;
        let e = VehicleParams::from_json(&serde_json::to_string(&bad).unwrap())
            .unwrap_err()
            .to_string();
        assert!(e.contains("mass.sprung"), "{e}");
        let mut bad = p;
        bad.geometry.sprung_cg_to_front = 4.0;
        let e = bad.validate().unwrap_err().to_string();
        assert!(e.contains("geometry.sprung_cg_to_front"), "{e}");
        assert!(matches!(
            VehicleParams::from_json("{\"name\": 3}"),
            Err(SimError::ParameterFile(_))
        ));
    }
}
