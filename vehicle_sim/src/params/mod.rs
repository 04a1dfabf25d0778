//! Vehicle parameters as data: the types here, the presets (the Land Rover Defender 110, a 1:5
//! AutoRally-like robot and CommonRoad's vehicles 1–3) in `presets`, JSON loading and the checks
//! of every value in `validation`.
//!
//! Values marked **[est]** are estimates (no published figure was found; they are chosen to be
//! physically plausible for the vehicle); all of them are parameters, not constants. Positions of
//! the sprung mass use its own centre of gravity (as CommonRoad does);
//! [`VehicleParams::total_cg`] gives the whole vehicle's.

mod presets;
mod validation;

pub use presets::COMMONROAD_MAX_ACCEL;

#[cfg(test)]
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
    /// with the Defender's range, so the paper's sampling variances keep their meaning; its
    /// limits are the servo's (`max_angle`, `max_rate`) times the ratio.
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

impl Engine {
    /// Total ratio engine : wheel in `gear`.
    pub(crate) fn total_ratio(&self, gear: usize) -> f64 {
        self.gears[gear] * self.transfer * self.final_drive
    }

    /// Engine speed [rpm] for a mean driven-wheel speed ω̄ [rad/s] in `gear`.
    pub(crate) fn rpm(&self, gear: usize, mean_wheel_speed: f64) -> f64 {
        const RPM: f64 = 60.0 / (2.0 * std::f64::consts::PI);
        self.total_ratio(gear) * mean_wheel_speed * RPM
    }

    /// The gear a moving start should be in at wheel speed ω [rad/s]: the highest whose engine
    /// speed stays above the downshift speed (first gear at standstill).
    pub(crate) fn gear_for(&self, wheel_speed: f64) -> usize {
        (0..self.gears.len())
            .rev()
            .find(|&g| self.rpm(g, wheel_speed) >= 1.2 * self.downshift_rpm)
            .unwrap_or(0)
    }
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

impl VehicleParams {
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
    fn commonroad_presets_carry_their_yaml_values() {
        // Values of parameters_vehicle{1,2,3}.yaml, read here independently of the table.
        for (id, m_s, k_zt, v_min) in [
            (1, 1094.542720290477, 189785.5477234252, -13.9),
            (2, 965.7108098804363, 158294.1398119115, -13.6),
            (3, 1316.6086552490374, 212641.56722464017, -11.2),
        ] {
            let p = VehicleParams::commonroad(id).unwrap();
            assert_eq!(p.mass.sprung, m_s);
            assert_eq!(p.tire.vertical_stiffness, k_zt);
            let Powertrain::Direct { speed_range, .. } = p.powertrain else {
                panic!("commonroad{id} drives directly");
            };
            assert_eq!(speed_range.map(|r| r[0]), Some(v_min));
        }
        assert!(VehicleParams::commonroad(4).is_err());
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
