//! Loading and validation: a JSON parameter file is parsed into the schema, then every value is
//! checked and the first bad one named.

use super::*;
use crate::SimError;

impl VehicleParams {
    /// Checks every value: positive masses and lengths, a CG between the axles and above the
    /// wheel centres, consistent body dimensions, sane controller and integration settings.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = SimError::invalid;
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
        // `check!(rule, obj, "prefix": a, b)` applies `rule` to `obj.a`, `obj.b`, naming them
        // `prefix.a`, `prefix.b` in the error.
        macro_rules! check {
            ($rule:ident, $obj:ident, $prefix:literal: $($field:ident),+) => {
                $($rule(concat!($prefix, ".", stringify!($field)), $obj.$field)?;)+
            };
        }
        let m = &self.mass;
        check!(pos, m, "mass": sprung, unsprung_front, unsprung_rear);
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
        check!(pos, g, "geometry": wheelbase, track_front, track_rear, body_length, body_width);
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
        check!(pos, s, "suspension": spring_front, spring_rear);
        check!(nonneg, s, "suspension": damper_front, damper_rear);
        check!(pos, s, "suspension": travel, stop_ramp);
        check!(nonneg, s, "suspension": stop_stiffness_factor);
        if s.kind == SuspensionKind::BeamAxle {
            check!(pos, s, "suspension": spring_track);
            check!(pos, m, "mass": axle_roll_inertia_front, axle_roll_inertia_rear);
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
        check!(pos, t, "tire": radius, width, vertical_stiffness);
        check!(nonneg, t, "tire": vertical_damping);
        check!(pos, t, "tire": spin_inertia, relaxation_longitudinal, relaxation_lateral);
        check!(nonneg, t, "tire": rolling_resistance, low_speed_damping);
        check!(pos, t, "tire": low_speed);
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
        check!(pos, st, "steering": ratio, max_angle, max_rate, time_constant);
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
                check!(pos, e, "powertrain": idle_rpm);
                if e.max_rpm <= e.idle_rpm {
                    return bad("powertrain.max_rpm", "must exceed idle_rpm");
                }
                check!(pos, e, "powertrain": transfer, final_drive);
                if !(e.efficiency > 0.0 && e.efficiency <= 1.0) {
                    return bad("powertrain.efficiency", "must be in (0, 1]");
                }
                check!(pos, e, "powertrain": time_constant, inertia);
                if !(e.downshift_rpm < e.upshift_rpm_light && e.upshift_rpm_light <= e.upshift_rpm_full) {
                    return bad(
                        "powertrain.downshift_rpm",
                        "shift speeds must satisfy downshift < upshift_light ≤ upshift_full",
                    );
                }
                check!(nonneg, e, "powertrain": shift_time, shift_dwell);
            }
            Powertrain::Motor(mo) => {
                check!(pos, mo, "powertrain": stall_torque, no_load_speed);
                check!(nonneg, mo, "powertrain": reflected_inertia);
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
        check!(nonneg, b, "brakes": max_torque);
        if !(0.0..=1.0).contains(&b.front_share) {
            return bad("brakes.front_share", "must be in [0, 1]");
        }
        check!(nonneg, b, "brakes": time_constant);
        nonneg("aero.drag_area", self.aero.drag_area)?;
        nonneg("aero.air_density", self.aero.air_density)?;
        let sc = &self.speed_control;
        check!(nonneg, sc, "speed_control": throttle_kp, throttle_ki, brake_kp, brake_ki, deadband);
        check!(pos, sc, "speed_control": period);
        if !(self.step > 0.0 && self.step <= 2e-3) {
            return bad("step", "must be in (0, 2 ms]");
        }
        let ratio = sc.period / self.step;
        if (ratio - ratio.round()).abs() > 1e-9 {
            return bad("step", "must divide speed_control.period into whole steps");
        }
        Ok(())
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
}
