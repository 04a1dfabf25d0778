//! The presets: the Land Rover Defender 110, the 1:5 AutoRally-like robot (and its Coulomb-tyre
//! variant), CommonRoad's vehicles 1–3 and their tyre set, and the paper's speed-controller gains.

use super::*;
use crate::SimError;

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

/// CommonRoad's a_max of vehicles 1–3 (`longitudinal.a_max`) [m/s²].
pub const COMMONROAD_MAX_ACCEL: f64 = 11.5;

/// CommonRoad's vehicle parameters, one row per vehicle, columns named as in its YAML files.
const COMMONROAD_VEHICLES: &str = include_str!("../../data/commonroad_vehicles.csv");

/// One vehicle's row of [`COMMONROAD_VEHICLES`].
struct CommonRoadRow {
    name: String,
    columns: Vec<(&'static str, f64)>,
}

impl CommonRoadRow {
    /// The value of column `name`.
    fn value(&self, name: &str) -> Result<f64, SimError> {
        match self.columns.iter().find(|(c, _)| *c == name) {
            Some(&(_, v)) => Ok(v),
            None => SimError::invalid(
                "commonroad id",
                &format!("commonroad_vehicles.csv has no column {name}"),
            ),
        }
    }
}

/// The row of CommonRoad vehicle `id`.
fn commonroad_row(id: u8) -> Result<CommonRoadRow, SimError> {
    let bad = |problem: String| SimError::InvalidParameter {
        field: "commonroad id".into(),
        problem,
    };
    let mut lines = COMMONROAD_VEHICLES.lines().filter(|l| !l.starts_with('#'));
    let header: Vec<&'static str> = lines.next().unwrap_or_default().split(',').collect();
    for line in lines {
        let cells: Vec<&str> = line.split(',').collect();
        if cells.first() != Some(&id.to_string().as_str()) {
            continue;
        }
        let mut columns = Vec::with_capacity(header.len());
        for (&c, v) in header.iter().zip(&cells).skip(2) {
            let v = v
                .parse()
                .map_err(|_| bad(format!("commonroad_vehicles.csv: {c} = {v:?} is not a number")))?;
            columns.push((c, v));
        }
        return Ok(CommonRoadRow {
            name: cells.get(1).copied().unwrap_or_default().to_string(),
            columns,
        });
    }
    Err(bad(format!("{id} is not one of CommonRoad's vehicles 1, 2, 3")))
}

/// The sprung body's yaw inertia about its own CG that makes the model's whole-vehicle yaw
/// inertia CommonRoad's I_z: I_z less the sprung mass's offset from the total CG, the axles as
/// point masses at their distances from it, and the yaw inertia the model gives each beam axle
/// (its roll inertia I_u).
fn commonroad_sprung_yaw_inertia(row: &CommonRoadRow) -> Result<f64, SimError> {
    let col = |name: &str| row.value(name);
    let (ms, muf, mur, a, b) = (col("m_s")?, col("m_uf")?, col("m_ur")?, col("a")?, col("b")?);
    let (iz, iuf, iur) = (col("I_z")?, col("I_uf")?, col("I_ur")?);
    let l = a + b;
    let m = ms + muf + mur;
    // Total CG behind the front axle; the sprung CG is at a.
    let x = (ms * a + mur * l) / m;
    Ok(iz - ms * (a - x).powi(2) - muf * x * x - mur * (l - x).powi(2) - iuf - iur)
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
                // A virtual steering wheel with the Defender's range: ±8.84 rad ↔ ±0.3665 rad,
                // so the controllers' action (δ, v_des) keeps Table I's units on both vehicles.
                ratio: 0.52 * 17.0 / 0.3665,
                // The servo's own limits, from the AutoRally platform's description
                // (AutoRally/autorally, `autorally_description/urdf/autoRallyPlatform.urdf.xacro`):
                // steering joints ±21° = ±0.3665 rad; a Savox SV-0235MG servo at 7.4 V, no-load
                // speed 0.13 s per 60° = 8.055 rad/s (194 rad/s of the virtual wheel).
                max_angle: 0.3665,
                max_rate: 8.055,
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
    /// its `parameters_vehicle{id}.yaml` (the table `data/commonroad_vehicles.csv`): masses, sprung CG position and height, inertias, track
    /// widths, suspension spring and damper rates per side, auxiliary roll stiffness (CommonRoad's
    /// negative K_ts as a positive anti-roll stiffness), tyre stiffness and radius, wheel inertia,
    /// brake split, front/rear drive split, steering limits, camber gains, roll axes at ground
    /// level. The longitudinal input is a direct drive force (CommonRoad's acceleration input).
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for an id other than 1, 2 or 3.
    pub fn commonroad(id: u8) -> Result<Self, SimError> {
        let row = commonroad_row(id)?;
        let col = |name: &str| row.value(name);
        let ms = col("m_s")?;
        let muf = col("m_uf")?;
        let mur = col("m_ur")?;
        let a = col("a")?;
        let b = col("b")?;
        let ix = col("I_phi")?;
        let iy = col("I_y")?;
        let ksf = col("K_sf")?;
        let kdf = col("K_sdf")?;
        let ksr = col("K_sr")?;
        let kdr = col("K_sdr")?;
        let tf = col("T_f")?;
        let tr = col("T_r")?;
        let ktsf = col("K_tsf")?;
        let ktsr = col("K_tsr")?;
        let kzt = col("K_zt")?;
        let hs = col("h_s")?;
        let iuf = col("I_uf")?;
        let iur = col("I_ur")?;
        let tsb = col("T_sb")?;
        let tse = col("T_se")?;
        let df = col("D_f")?;
        let dmax = col("delta_max")?;
        let len = col("length")?;
        let wid = col("width")?;
        let vmax = col("v_max")?;
        let (v_switch, v_min) = (col("v_switch")?, col("v_min")?);
        let mut v = Self::defender110();
        v.name = row.name.clone();
        v.mass = MassParams {
            sprung: ms,
            unsprung_front: muf,
            unsprung_rear: mur,
            sprung_inertia: [ix, iy, commonroad_sprung_yaw_inertia(&row)?],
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
}
