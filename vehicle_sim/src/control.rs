//! The paper's low-level PI speed controller (100 Hz): throttle (K_p, K_i) = (0.35, 1.0), brake
//! (0.18, 0.3). The paper gives only the gains; the rest are our choices, recorded in
//! [`SpeedControl`]:
//!
//! * **Branches.** With e = v_des − v_x: while e ≥ −deadband the throttle branch is active,
//!   `throttle = clamp(K_p e + K_i I_t, 0, 1)`, brake 0; otherwise the brake branch,
//!   `brake = clamp(K_p,b (−e) + K_i,b I_b, 0, 1)`, throttle 0. Switching branches resets the
//!   other branch's integrator, so a brake application never starts from a stale throttle
//!   integral (and vice versa). The deadband lets small overspeed coast instead of braking.
//! * **Anti-windup** by conditional integration: the integrator only moves when the output is
//!   not saturated, or when the error would bring it back out of saturation.
//! * **Speed measured** is the true longitudinal speed (sensor noise is applied to the
//!   observation channel only, never fed back into the vehicle).

use crate::params::SpeedControl;

/// (throttle, brake) from the speed error, updating the integrators (`it`, `ib`) in place.
pub fn pi_speed(c: &SpeedControl, target: f64, speed: f64, it: &mut f64, ib: &mut f64) -> (f64, f64) {
    let e = target - speed;
    let dt = c.period;
    if e >= -c.deadband {
        *ib = 0.0;
        let raw = c.throttle_kp * e + c.throttle_ki * *it;
        let saturated_high = raw >= 1.0 && e > 0.0;
        let saturated_low = raw <= 0.0 && e < 0.0;
        if !saturated_high && !saturated_low {
            *it += e * dt;
        }
        ((c.throttle_kp * e + c.throttle_ki * *it).clamp(0.0, 1.0), 0.0)
    } else {
        *it = 0.0;
        let over = -e;
        let raw = c.brake_kp * over + c.brake_ki * *ib;
        if raw < 1.0 {
            *ib += over * dt;
        }
        (0.0, (c.brake_kp * over + c.brake_ki * *ib).clamp(0.0, 1.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn branches_switch_and_integrators_reset() {
        let c = SpeedControl::paper();
        let (mut it, mut ib) = (0.0, 0.0);
        let (t, b) = pi_speed(&c, 10.0, 8.0, &mut it, &mut ib);
        assert!((t - (0.35 * 2.0 + 1.0 * 0.02)).abs() < 1e-12 && b == 0.0);
        let (t, b) = pi_speed(&c, 5.0, 8.0, &mut it, &mut ib);
        assert_eq!(it, 0.0);
        assert!(t == 0.0 && (b - (0.18 * 3.0 + 0.3 * 0.03)).abs() < 1e-12);
    }

    #[test]
    fn integrator_does_not_wind_up_at_full_throttle() {
        let c = SpeedControl::paper();
        let (mut it, mut ib) = (0.0, 0.0);
        for _ in 0..10_000 {
            pi_speed(&c, 30.0, 0.0, &mut it, &mut ib);
        }
        // The proportional term alone saturates, so the integral never grows.
        assert_eq!(it, 0.0);
    }
}
