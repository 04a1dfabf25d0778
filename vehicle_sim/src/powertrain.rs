//! Engine map, automated gearbox with shift logic and torque interruption, open differentials,
//! DC motor, and brakes: the torques at the wheels and the wheel-spin accelerations.
//!
//! The driveline is solved exactly, without compliant shafts: with open differentials every
//! driven wheel receives the same share of the input torque, and the input's rotating inertia
//! loads only the common mode of the driven wheels. For n driven wheels with input torque T (at
//! the wheels), reflected inertia J and wheel loads τ_i:
//! `Σ ω̇_i = (T − Σ τ_i)/(I_w + J/n)`, `I_w ω̇_i = T/n − (J/n) ω̄̇ − τ_i`.

use crate::model::{VehicleModel, WHEELS};
use crate::params::{Engine, Powertrain};
use crate::state::{Continuous, Discrete};

/// Linear interpolation in a table of increasing x, clamped at both ends.
pub(crate) fn interp(table: &[(f64, f64)], x: f64) -> f64 {
    let (first, last) = (table[0], table[table.len() - 1]);
    if x <= first.0 {
        return first.1;
    }
    if x >= last.0 {
        return last.1;
    }
    let i = table.partition_point(|p| p.0 <= x) - 1;
    let (a, b) = (table[i], table[i + 1]);
    a.1 + (b.1 - a.1) * (x - a.0) / (b.0 - a.0)
}

/// Engine speed [rpm] the torque map is read at: the driveline speed when the clutch is closed,
/// a slipping-clutch launch speed below idle (rising with throttle toward 1500 rpm).
fn map_rpm(e: &Engine, gear: usize, mean_wheel_speed: f64, throttle: f64) -> f64 {
    let driven = e.rpm(gear, mean_wheel_speed);
    let launch = e.idle_rpm + throttle * (1500.0f64.max(e.idle_rpm) - e.idle_rpm);
    driven
        .max(e.idle_rpm)
        .max(if driven < e.idle_rpm { launch } else { 0.0 })
}

/// Torque the engine is commanded to make [N m]: drag + throttle·(full load − drag), cut above
/// the rev limiter.
fn engine_command(e: &Engine, rpm: f64, throttle: f64) -> f64 {
    let drag = interp(&e.drag, rpm);
    if rpm >= e.max_rpm {
        return drag;
    }
    drag + throttle * (interp(&e.full_load, rpm) - drag)
}

/// The brake pedal ∈ [0, 1]: the driver's, or under CommonRoad's acceleration input −a/a_max
/// (so the brake torque is m R_w |a|, as CommonRoad applies it).
fn brake_pedal(model: &VehicleModel, d: &Discrete) -> f64 {
    match (&model.params.powertrain, d.accel_command) {
        (Powertrain::Direct { max_accel, .. }, Some(a)) => (-a / max_accel).clamp(0.0, 1.0),
        _ => d.brake_pedal,
    }
}

/// Brake activation per axle (front, rear): the lagged state, or the pedal itself when the
/// brakes have no lag.
fn brake_activation(model: &VehicleModel, x: &Continuous, d: &Discrete) -> [f64; 2] {
    if model.params.brakes.time_constant > 0.0 {
        x.brake
    } else {
        [brake_pedal(model, d); 2]
    }
}

/// The time derivatives of the wheel spins and of the engine and brake lags, given each wheel's
/// load torque `load[i]` = F_x R_e + rolling-resistance moment (positive resists forward spin).
/// `net[i]` receives the wheel's net torque without its brake, for the stop latch.
pub(crate) fn wheel_dynamics(
    model: &VehicleModel,
    x: &Continuous,
    d: &Discrete,
    load: &[f64; WHEELS],
    rate: &mut Continuous,
    net_out: &mut [f64; WHEELS],
) {
    let p = &model.params;
    let iw = p.tire.spin_inertia;
    let driven = model.driven;
    let n_driven = driven.iter().filter(|&&b| b).count() as f64;
    let mean_driven = (0..WHEELS)
        .filter(|&i| driven[i])
        .map(|i| x.wheel_speed[i])
        .sum::<f64>()
        / n_driven;

    // Input torque at the wheels (all driven wheels together) and reflected inertia.
    let (mut torque, mut inertia) = (0.0, 0.0);
    match &p.powertrain {
        Powertrain::Engine(e) => {
            let rpm = map_rpm(e, d.gear, mean_driven, d.throttle);
            rate.engine_torque = (engine_command(e, rpm, d.throttle) - x.engine_torque) / e.time_constant;
            if d.shift_remaining <= 0.0 {
                let i = e.total_ratio(d.gear);
                if e.rpm(d.gear, mean_driven) >= e.idle_rpm {
                    torque = e.efficiency * i * x.engine_torque;
                    inertia = e.efficiency * i * i * e.inertia;
                } else {
                    // Below idle the clutch slips: it passes the engine's (launch) torque but
                    // never its drag, and decouples its inertia; at closed throttle it is open.
                    torque = e.efficiency * i * x.engine_torque.max(0.0);
                }
            }
        }
        Powertrain::Motor(m) => {
            // The motor's torque builds up with the same lag as the state models (the command
            // itself is T_stall (1 − ω/ω₀) at the throttle).
            let cmd = d.throttle * m.stall_torque * (1.0 - mean_driven / m.no_load_speed).clamp(0.0, 1.0);
            rate.engine_torque = (cmd - x.engine_torque) / 0.01;
            torque = x.engine_torque;
            inertia = m.reflected_inertia;
        }
        Powertrain::Direct {
            max_accel, drive_lag, ..
        } => {
            let r = p.tire.radius;
            let cmd = match d.accel_command {
                Some(a) => model.total_mass * a.max(0.0) * r,
                None => d.throttle * model.total_mass * max_accel * r,
            };
            // A zero lag applies the command at once (the state then stays unused).
            if *drive_lag > 0.0 {
                rate.engine_torque = (cmd - x.engine_torque) / drive_lag;
                torque = x.engine_torque;
            } else {
                rate.engine_torque = 0.0;
                torque = cmd;
            }
        }
    }

    // Brake lags toward the pedal (or follows it at once with a zero lag); torque per wheel.
    let tau_b = p.brakes.time_constant;
    let pedal = brake_pedal(model, d);
    rate.brake = if tau_b > 0.0 {
        [(pedal - x.brake[0]) / tau_b, (pedal - x.brake[1]) / tau_b]
    } else {
        [0.0; 2]
    };
    let activation = brake_activation(model, x, d);
    let per_wheel = [
        0.5 * p.brakes.max_torque * p.brakes.front_share,
        0.5 * p.brakes.max_torque * (1.0 - p.brakes.front_share),
    ];
    let brake_torque = |i: usize| per_wheel[i / 2] * activation[i / 2].clamp(0.0, 1.0);

    // Driven wheels not held by their brakes share the common mode: with S = Σ_free ω̇,
    // S (I_w + n_free J/n²) = (n_free/n) T − Σ_free (τ_i + T_b,i sgn ω_i).
    let mut sum_load = 0.0;
    let mut n_free = 0.0;
    for i in 0..WHEELS {
        if driven[i] && !d.brake_held[i] {
            sum_load += load[i] + brake_torque(i) * x.wheel_speed[i].signum();
            n_free += 1.0;
        }
    }
    let share = torque / n_driven;
    let common = if n_free > 0.0 {
        (share * n_free - sum_load) / (iw + n_free * inertia / (n_driven * n_driven))
    } else {
        0.0
    };
    // ω̄̇ of the driven set (held wheels contribute 0).
    let mean_accel = common / n_driven;
    for i in 0..WHEELS {
        let tb = brake_torque(i);
        let drive = if driven[i] {
            share - inertia / n_driven * mean_accel
        } else {
            0.0
        };
        let net = drive - load[i];
        net_out[i] = net;
        rate.wheel_speed[i] = if d.brake_held[i] {
            // The latch holds while the brake can resist the net torque.
            if net.abs() <= tb {
                0.0
            } else {
                (net - tb * net.signum()) / iw
            }
        } else {
            (net - tb * x.wheel_speed[i].signum()) / iw
        };
    }
}

/// Between steps: gear shifts (with dwell and torque interruption) and the brake stop latches.
pub(crate) fn update_discrete(
    model: &VehicleModel,
    x: &mut Continuous,
    d: &mut Discrete,
    net_torque: &[f64; WHEELS],
    dt: f64,
) {
    let p = &model.params;
    if let Powertrain::Engine(e) = &p.powertrain {
        d.time_in_gear += dt;
        if d.shift_remaining > 0.0 {
            d.shift_remaining -= dt;
        } else {
            let n = model.driven.iter().filter(|&&b| b).count() as f64;
            let mean = (0..WHEELS)
                .filter(|&i| model.driven[i])
                .map(|i| x.wheel_speed[i])
                .sum::<f64>()
                / n;
            let rpm = e.rpm(d.gear, mean);
            let up = e.upshift_rpm_light + d.throttle * (e.upshift_rpm_full - e.upshift_rpm_light);
            if d.time_in_gear >= e.shift_dwell {
                if rpm > up && d.gear + 1 < e.gears.len() {
                    d.gear += 1;
                    d.shift_remaining = e.shift_time;
                    d.time_in_gear = 0.0;
                } else if rpm < e.downshift_rpm && d.gear > 0 {
                    d.gear -= 1;
                    d.shift_remaining = e.shift_time;
                    d.time_in_gear = 0.0;
                }
            }
        }
    }
    // A wheel whose spin has come to (near) rest under a brake that can hold it is held at 0.
    let per_wheel = [
        0.5 * p.brakes.max_torque * p.brakes.front_share,
        0.5 * p.brakes.max_torque * (1.0 - p.brakes.front_share),
    ];
    let activation = brake_activation(model, x, d);
    for i in 0..WHEELS {
        let tb = per_wheel[i / 2] * activation[i / 2].clamp(0.0, 1.0);
        // Largest speed change one step of full brake torque can make: below it, the brake
        // would reverse the wheel within the step.
        let latch = (tb / p.tire.spin_inertia * dt).max(1e-3);
        if tb > 0.0 && (d.brake_held[i] || x.wheel_speed[i].abs() < latch) && net_torque[i].abs() <= tb {
            d.brake_held[i] = true;
            x.wheel_speed[i] = 0.0;
        } else {
            d.brake_held[i] = false;
        }
    }
}
