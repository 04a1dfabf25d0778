//! The simulator against physics: statics, steady-state cornering, braking, ride frequencies,
//! energy, grade holding, tilt-table rollover, convergence over a bump, acceleration and top
//! speed, gear shifts, the robot's speed loop, determinism and parameter validation.

use std::sync::Arc;
use tests::assert_rel;
use vehicle_sim::Vec3;
use vehicle_sim::dynamics::{ContactPlane, mechanical_energy};
use vehicle_sim::integrate::physics_step;
use vehicle_sim::params::{SuspensionKind, TireModel};
use vehicle_sim::sim::control_step;
use vehicle_sim::terrain::{Bump, HeightGrid, Layer, Terrain};
use vehicle_sim::tire::{cornering_stiffness, locked_wheel_friction};
use vehicle_sim::world::{FieldConfig, World};
use vehicle_sim::*;

const G: f64 = 9.81;

fn flat_world(mu: f64) -> World {
    FieldConfig::open_ground(mu).build()
}

fn world_with(terrain: Terrain) -> World {
    let mut w = flat_world(0.7);
    w.terrain = terrain;
    w
}

/// Holds `action` for `periods` control periods (10 ms each) on the default contact.
fn hold(model: &VehicleModel, world: &World, state: &mut VehicleState, action: Action, periods: usize) {
    for _ in 0..periods {
        control_step(model, world, &SimConfig::default(), state, action);
    }
}

fn settle(model: &VehicleModel, world: &World, state: &mut VehicleState, seconds: f64, brake: f64) {
    let n = (seconds / 0.01) as usize;
    hold(
        model,
        world,
        state,
        Action::SteerPedals {
            steer: 0.0,
            throttle: 0.0,
            brake,
        },
        n,
    );
}

#[test]
fn static_load_split_equals_m_g_b_over_l() {
    for params in [
        VehicleParams::defender110(),
        VehicleParams::autorally(),
        VehicleParams::commonroad(2).unwrap(),
    ] {
        let model = VehicleModel::new(params.clone()).unwrap();
        let world = flat_world(0.7);
        let mut s = VehicleState::at_rest(&model, 0.0, 0.0, 0.0, 0.0, 0.0);
        // Start 1 cm high so the vehicle really has to settle onto its tyres.
        s.x.position.z += 0.01;
        settle(&model, &world, &mut s, 4.0, 0.0);
        let d = physics_step(&model, &world.terrain, &SimConfig::default(), &mut s);
        let (a, _) = params.total_cg();
        let l = params.geometry.wheelbase;
        let expected_front = model.total_mass() * G * (l - a) / l;
        let front = d.wheel_load[0] + d.wheel_load[1];
        assert_rel(
            front,
            expected_front,
            0.01,
            &format!("{} front load [N]", params.name),
        );
        let total: f64 = d.wheel_load.iter().sum();
        assert!((total / (model.total_mass() * G) - 1.0).abs() < 0.005);
    }
}

/// Steady-state yaw rate at constant road-wheel angle δ and speed v.
fn steady_yaw_rate(model: &VehicleModel, world: &World, delta: f64, v: f64) -> f64 {
    let mut s = VehicleState::at_rest(model, 0.0, 0.0, 0.0, 0.0, v);
    let steer = delta * model.params.steering.ratio;
    let mut r_sum = 0.0;
    let n = 1500;
    for k in 0..n {
        control_step(
            model,
            world,
            &SimConfig::default(),
            &mut s,
            Action::SteerSpeed { steer, speed: v },
        );
        if k >= n - 300 {
            r_sum += s.x.angular_velocity.z;
        }
    }
    r_sum / 300.0
}

#[test]
fn steady_state_cornering_matches_linear_single_track_theory() {
    // A front-heavy Defender (CG at 35 % of the wheelbase, 65 % front load): with the tyres'
    // degressive cornering stiffness the front axle's stiffness per load is clearly lower, so the
    // understeer gradient is large against second-order effects (lateral load transfer, combined
    // slip), which are minimized by small lateral accelerations and no drag.
    let mut params = VehicleParams::defender110();
    params.geometry.sprung_cg_to_front = 0.3 * params.geometry.wheelbase;
    params.aero.drag_area = 0.0;
    params.tire.rolling_resistance = 0.0;
    let TireModel::MagicFormula(mf) = params.tire.model.clone() else {
        unreachable!()
    };
    let model = VehicleModel::new(params.clone()).unwrap();
    let world = flat_world(0.7);
    let loads = model.static_wheel_loads();
    let (a, _) = params.total_cg();
    let l = params.geometry.wheelbase;
    let b = l - a;
    let m = model.total_mass();
    // Axle cornering stiffnesses of the same tyre model at the static loads.
    let cf = 2.0 * cornering_stiffness(&mf, loads[0]);
    let cr = 2.0 * cornering_stiffness(&mf, loads[2]);
    let k_theory = m / l * (b / cf - a / cr);
    // δ = L/R + K a_y: least-squares slope over three steady states at 12 m/s.
    let v = 12.0;
    let pts: Vec<(f64, f64)> = [0.004, 0.008, 0.012]
        .iter()
        .map(|&delta| {
            let r = steady_yaw_rate(&model, &world, delta, v);
            (v * r, delta - l * r / v)
        })
        .collect();
    let n = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let k_sim = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>()
        / pts.iter().map(|p| (p.0 - mx).powi(2)).sum::<f64>();
    assert!(
        k_theory > 1e-3,
        "the test vehicle understeers clearly ({k_theory:.5})"
    );
    assert_rel(k_sim, k_theory, 0.05, "understeer gradient");
}

#[test]
fn locked_wheel_stopping_distance_is_v_squared_over_two_mu_g() {
    let mut params = VehicleParams::defender110();
    params.aero.drag_area = 0.0;
    let TireModel::MagicFormula(mf) = params.tire.model.clone() else {
        unreachable!()
    };
    let model = VehicleModel::new(params).unwrap();
    let world = flat_world(0.7);
    let mut s = VehicleState::at_rest(&model, 0.0, 0.0, 0.0, 0.0, 20.0);
    let mut lock: Option<(f64, f64)> = None;
    for _ in 0..1000 {
        control_step(&model, &world, &SimConfig::default(), &mut s, pedals(0.0, 1.0));
        if lock.is_none() && s.d.brake_held.iter().all(|&h| h) {
            lock = Some((s.x.position.x, s.x.velocity.x));
        }
        if s.x.velocity.x < 0.01 {
            break;
        }
    }
    let (x_lock, v_lock) = lock.expect("all four wheels lock under full brakes");
    let mu = locked_wheel_friction(&mf, model.static_wheel_loads()[0], 0.7);
    let expected = v_lock * v_lock / (2.0 * mu * G);
    let distance = s.x.position.x - x_lock;
    assert_rel(
        distance,
        expected,
        0.05,
        &format!("stop from {v_lock:.2} m/s, μ {mu:.3}"),
    );
}

/// Frequency [Hz] of a signal from its zero crossings (linear interpolation).
fn crossing_frequency(signal: &[f64], dt: f64) -> f64 {
    let mean = signal.iter().sum::<f64>() / signal.len() as f64;
    let mut crossings = Vec::new();
    for i in 1..signal.len() {
        let (a, b) = (signal[i - 1] - mean, signal[i] - mean);
        if a <= 0.0 && b > 0.0 {
            crossings.push((i as f64 - 1.0 + a / (a - b)) * dt);
        }
    }
    (crossings.len() - 1) as f64 / (crossings[crossings.len() - 1] - crossings[0])
}

#[test]
fn quarter_car_heave_and_wheel_hop_frequencies() {
    // A symmetric Defender (CG midway, equal axles, pitch inertia m_s·a·b) so heave and pitch
    // decouple and each axle is an exact two-mass quarter car; no damping anywhere.
    let mut p = VehicleParams::defender110();
    let l = p.geometry.wheelbase;
    p.geometry.sprung_cg_to_front = 0.5 * l;
    p.mass.unsprung_rear = p.mass.unsprung_front;
    p.suspension.spring_rear = p.suspension.spring_front;
    p.suspension.damper_front = 0.0;
    p.suspension.damper_rear = 0.0;
    p.tire.vertical_damping = 0.0;
    p.mass.sprung_inertia[1] = p.mass.sprung * 0.25 * l * l;
    assert_eq!(p.suspension.kind, SuspensionKind::BeamAxle);
    let model = VehicleModel::new(p.clone()).unwrap();
    let world = flat_world(0.7);
    // Per axle: M = diag(m_s/2, m_u), K = [[2k, −2k], [−2k, 2k + 2k_t]].
    let (ms, mu, k, kt) = (
        0.5 * p.mass.sprung,
        p.mass.unsprung_front,
        2.0 * p.suspension.spring_front,
        2.0 * p.tire.vertical_stiffness,
    );
    let (a11, a12, a22) = (k / ms, -k / (ms * mu).sqrt(), (k + kt) / mu);
    let tr = a11 + a22;
    let det = a11 * a22 - a12 * a12;
    let disc = (tr * tr / 4.0 - det).sqrt();
    let (w1, w2) = ((tr / 2.0 - disc).sqrt(), (tr / 2.0 + disc).sqrt());
    for (mode, omega) in [(0, w1), (1, w2)] {
        // Mode shape (sprung, unsprung) from (K − ω² M) u = 0: u_u = (k − ω² m_s)/k · u_s.
        let us = 1.0;
        let uu = (k - omega * omega * ms) / k * us;
        let scale = 0.003 / us.abs().max(uu.abs());
        let mut s = VehicleState::at_rest(&model, 0.0, 0.0, 0.0, 0.0, 0.0);
        s.x.position.z += scale * us;
        // The axle coordinates are relative to the body.
        s.x.suspension[0] = scale * (uu - us);
        s.x.suspension[2] = scale * (uu - us);
        let dt = p.step;
        let mut trace = Vec::new();
        for _ in 0..3000 {
            physics_step(&model, &world.terrain, &SimConfig::default(), &mut s);
            trace.push(if mode == 0 {
                s.x.position.z
            } else {
                s.x.position.z + s.x.suspension[0]
            });
        }
        let f = crossing_frequency(&trace, dt);
        let expected = omega / std::f64::consts::TAU;
        assert_rel(f, expected, 0.03, &format!("mode {mode} [Hz]"));
    }
}

#[test]
fn energy_is_conserved_without_dissipation() {
    let mut p = VehicleParams::defender110();
    p.suspension.damper_front = 0.0;
    p.suspension.damper_rear = 0.0;
    p.tire.vertical_damping = 0.0;
    p.tire.rolling_resistance = 0.0;
    p.aero.drag_area = 0.0;
    let model = VehicleModel::new(p).unwrap();
    // Frictionless ground: no tyre forces in the road plane, so nothing dissipates.
    let world = flat_world(0.0);
    let mut s = VehicleState::at_rest(&model, 0.0, 0.0, 0.0, 0.0, 0.0);
    let rest = mechanical_energy(&model, &flat_contacts(), G, &s.x);
    s.x.velocity = Vec3::new(3.0, 0.4, 0.05);
    s.x.angular_velocity = Vec3::new(0.25, 0.15, 0.4);
    s.x.suspension = [0.01, 0.01, -0.008, -0.012];
    s.x.suspension_rate = [0.05, -0.1, 0.03, 0.08];
    let e0 = mechanical_energy(&model, &flat_contacts(), G, &s.x);
    let mut worst = 0.0f64;
    for _ in 0..10_000 {
        physics_step(&model, &world.terrain, &SimConfig::default(), &mut s);
        let e = mechanical_energy(&model, &flat_contacts(), G, &s.x);
        worst = worst.max((e - e0).abs());
    }
    let relative = worst / (e0 - rest);
    assert!(
        relative < 1e-4,
        "energy drift {worst:.3e} J of {:.1} J ({relative:.2e})",
        e0 - rest
    );
}

fn flat_contacts() -> [ContactPlane; 4] {
    [ContactPlane {
        point: Vec3::ZERO,
        normal: Vec3::Z,
        mu: 0.0,
    }; 4]
}

#[test]
fn brakes_hold_the_vehicle_on_a_20_percent_grade() {
    let model = VehicleModel::new(VehicleParams::defender110()).unwrap();
    let grade = 0.2;
    for facing in [0.0, std::f64::consts::PI] {
        let world = world_with(Terrain {
            layers: vec![Layer::Plane {
                z0: 0.0,
                slope_x: grade,
                slope_y: 0.0,
            }],
            mu: 0.7,
        });
        let pitch = -grade.atan() * if facing == 0.0 { 1.0 } else { -1.0 };
        let mut s = VehicleState::at_rest(&model, 0.0, 0.0, 0.0, facing, 0.0);
        s.x.orientation = vehicle_sim::Quat::from_euler(0.0, pitch, facing);
        s.x.position.z += 0.02;
        settle(&model, &world, &mut s, 5.0, 1.0);
        let start = s.x.position;
        settle(&model, &world, &mut s, 10.0, 1.0);
        let moved = (s.x.position - start).norm();
        assert!(moved < 0.01, "facing {facing}: crept {moved:.4} m in 10 s");
        assert!(s.x.velocity.norm() < 1e-3);
    }
}

/// tan θ of the tilt angle at which both uphill wheels lift, tilting the table (gravity) about
/// the vehicle's x axis at 0.5°/s (quasi-static).
fn tilt_table(params: VehicleParams) -> (f64, f64) {
    let model = VehicleModel::new(params).unwrap();
    // High friction so the tyres hold sideways until the vehicle tips.
    let world = flat_world(1.5);
    let mut s = VehicleState::at_rest(&model, 0.0, 0.0, 0.0, 0.0, 0.0);
    let mut config = SimConfig::default();
    let steps = (80.0 / 0.5 / model.params.step) as usize;
    for k in 0..steps {
        let theta = 0.5f64.to_radians() * k as f64 * model.params.step;
        config.gravity = Vec3::new(0.0, -G * theta.sin(), -G * theta.cos());
        let d = physics_step(&model, &world.terrain, &config, &mut s);
        if d.wheel_load[0] == 0.0 && d.wheel_load[2] == 0.0 {
            return (theta.tan(), model.static_stability_factor());
        }
    }
    panic!("the vehicle did not tip before 80°");
}

#[test]
fn tilt_table_rollover_threshold_matches_the_static_stability_factor() {
    // The law: a vehicle without compliance tips where tan θ = T/(2h). Stiffen suspension roll
    // (anti-roll bars), tyres (vertical) and the tyres' standstill lateral spring (relaxation
    // length) by orders of magnitude.
    let mut rigid = VehicleParams::defender110();
    rigid.suspension.anti_roll_front = 2e6;
    rigid.suspension.anti_roll_rear = 2e6;
    rigid.tire.vertical_stiffness = 3e7;
    rigid.tire.relaxation_lateral = 0.02;
    rigid.tire.relaxation_longitudinal = 0.02;
    rigid.step = 2e-4;
    let (tan_theta, ssf) = tilt_table(rigid);
    assert_rel(tan_theta, ssf, 0.10, "rigid limit: tan θ vs SSF");
    // The compliant Defender tips earlier (body roll ≈ 6°/g, tyre deflection), as real vehicles
    // on tilt tables do, but not by more than 20 %.
    let (tan_theta, ssf) = tilt_table(VehicleParams::defender110());
    assert!(
        tan_theta < ssf && tan_theta > 0.8 * ssf,
        "Defender: tan θ = {tan_theta:.3} vs SSF {ssf:.3}"
    );
}

/// Peak |vertical acceleration| of the sprung mass crossing a 0.3 m ridge at `speed`.
fn bump_peak(cell: f64, step: f64, speed: f64) -> f64 {
    let mut p = VehicleParams::defender110();
    p.step = step;
    let model = VehicleModel::new(p).unwrap();
    let ridge = Terrain {
        layers: vec![Layer::Bumps(vec![Bump {
            x: 15.0,
            y: 0.0,
            radius: 12.0,
            height: 0.3,
            stretch: 1.0 / 12.0,
        }])],
        mu: 0.7,
    };
    let grid = HeightGrid::from_fn(
        -5.0,
        -4.0,
        cell,
        (40.0 / cell) as usize + 1,
        (8.0 / cell) as usize + 1,
        |x, y| ridge.height(x, y),
    );
    let world = world_with(Terrain {
        layers: vec![Layer::Grid(grid)],
        mu: 0.7,
    });
    let mut s = VehicleState::at_rest(&model, 0.0, 0.0, 0.0, 0.0, speed);
    let config = SimConfig::offroad();
    let mut peak = 0.0f64;
    let steps = ((25.0 / speed) / step) as usize;
    let per_period = (0.01 / step).round() as usize;
    for k in 0..steps {
        if k % per_period == 0 {
            let (t, b) = vehicle_sim::control::pi_speed(
                &model.params.speed_control,
                speed,
                s.x.velocity.x,
                &mut s.d.pi_throttle,
                &mut s.d.pi_brake,
            );
            s.d.throttle = t;
            s.d.brake_pedal = b;
        }
        let d = physics_step(&model, &world.terrain, &config, &mut s);
        let a =
            s.x.orientation
                .to_matrix()
                .mul_vec(d.velocity_rate + s.x.angular_velocity.cross(s.x.velocity));
        peak = peak.max(a.z.abs());
    }
    peak
}

#[test]
fn bump_response_converges_in_grid_and_step() {
    for speed in [5.0, 10.0] {
        let base = bump_peak(0.05, 1e-3, speed);
        let fine_grid = bump_peak(0.025, 1e-3, speed);
        let fine_step = bump_peak(0.05, 5e-4, speed);
        assert!(
            base > 2.0,
            "{speed} m/s: the ridge must excite the body ({base:.2} m/s²)"
        );
        assert_rel(fine_grid, base, 0.10, &format!("{speed} m/s: finer grid [m/s²]"));
        assert_rel(fine_step, base, 0.10, &format!("{speed} m/s: finer step [m/s²]"));
    }
}

#[test]
fn defender_accelerates_to_100_kmh_in_about_15_8_s_and_tops_out_near_145_kmh() {
    let model = VehicleModel::new(VehicleParams::defender110()).unwrap();
    let world = flat_world(0.7);
    let mut s = VehicleState::at_rest(&model, 0.0, 0.0, 0.0, 0.0, 0.0);
    let mut t100 = None;
    let mut gears = Vec::new();
    for k in 0..20_000 {
        control_step(&model, &world, &SimConfig::default(), &mut s, pedals(1.0, 0.0));
        if t100.is_none() && s.x.velocity.x >= 100.0 / 3.6 {
            t100 = Some((k + 1) as f64 * 0.01);
        }
        if gears.last() != Some(&s.d.gear) {
            gears.push(s.d.gear);
        }
    }
    let t100 = t100.expect("reaches 100 km/h");
    assert!((t100 / 15.8 - 1.0).abs() < 0.10, "0–100 km/h in {t100:.1} s");
    let top = s.x.velocity.x * 3.6;
    assert!((top / 145.0 - 1.0).abs() < 0.10, "top speed {top:.1} km/h");
    assert_eq!(gears, vec![0, 1, 2, 3, 4, 5], "upshifts through every gear");
}

#[test]
fn gearbox_shifts_up_and_down() {
    let model = VehicleModel::new(VehicleParams::defender110()).unwrap();
    let world = flat_world(0.7);
    let mut s = VehicleState::at_rest(&model, 0.0, 0.0, 0.0, 0.0, 0.0);
    hold(
        &model,
        &world,
        &mut s,
        Action::SteerSpeed {
            steer: 0.0,
            speed: 25.0,
        },
        2500,
    );
    let high = s.d.gear;
    assert!(high >= 3, "at 25 m/s in gear {}", high + 1);
    hold(
        &model,
        &world,
        &mut s,
        Action::SteerSpeed {
            steer: 0.0,
            speed: 3.0,
        },
        2500,
    );
    assert!(
        s.d.gear + 2 <= high,
        "slowing to 3 m/s downshifted from {} to {}",
        high + 1,
        s.d.gear + 1
    );
    assert!((s.x.velocity.x - 3.0).abs() < 0.3);
}

#[test]
fn robot_holds_15_kmh() {
    let model = Arc::new(VehicleModel::new(VehicleParams::autorally()).unwrap());
    // A field large enough for 15 s in a straight line.
    let world = Arc::new(FieldConfig::default().build());
    let mut sim = Sim::new(model, world, SimConfig::default(), NoiseModel::none(), 0, 0.0);
    let target = 15.0 / 3.6;
    let mut speeds = Vec::new();
    for k in 0..1500 {
        let r = sim.step(Action::SteerSpeed {
            steer: 0.0,
            speed: target,
        });
        assert!(!r.events.iter().any(Event::is_terminal), "{:?}", r.events);
        if k >= 1000 {
            speeds.push(sim.state().x.velocity.x);
        }
    }
    let mean = speeds.iter().sum::<f64>() / speeds.len() as f64;
    let worst = speeds.iter().map(|v| (v - target).abs()).fold(0.0, f64::max);
    assert!((mean - target).abs() < 0.02 * target, "mean {mean:.3} m/s");
    assert!(worst < 0.05 * target, "worst deviation {worst:.3} m/s");
}

#[test]
fn same_seed_gives_an_identical_trajectory() {
    let model = Arc::new(VehicleModel::new(VehicleParams::defender110()).unwrap());
    let world = Arc::new(FieldConfig::default().build());
    let run = |seed: u64| {
        let mut sim = Sim::new(
            model.clone(),
            world.clone(),
            SimConfig::default(),
            NoiseModel::paper(),
            seed,
            5.0,
        );
        (0..300)
            .map(|k| {
                let steer = 3.0 * (k as f64 * 0.02).sin();
                let r = sim.step(Action::SteerSpeed { steer, speed: 12.0 });
                (r.observation.noisy, r.observation.position)
            })
            .collect::<Vec<_>>()
    };
    let (a, b, c) = (run(7), run(7), run(8));
    assert!(a == b, "same seed, different trajectories");
    assert!(
        a.iter().zip(&c).all(|(x, y)| x.1 == y.1),
        "noise must not feed back into the physics"
    );
    assert!(
        a.iter().zip(&c).any(|(x, y)| x.0 != y.0),
        "another seed gives other noise"
    );
}

#[test]
fn a_bad_parameter_file_is_a_typed_error() {
    let dir = std::env::temp_dir().join(format!("vehicle-params-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut p = VehicleParams::defender110();
    p.mass.sprung = -10.0;
    let path = dir.join("bad.json");
    std::fs::write(&path, serde_json::to_string(&p).unwrap()).unwrap();
    match VehicleParams::from_json(&std::fs::read_to_string(&path).unwrap()) {
        Err(SimError::InvalidParameter { field, .. }) => assert_eq!(field, "mass.sprung"),
        other => panic!("expected InvalidParameter, got {other:?}"),
    }
    let mut p = VehicleParams::defender110();
    p.geometry.front_overhang = 10.0;
    assert!(
        matches!(p.validate(), Err(SimError::InvalidParameter { field, .. }) if field == "geometry.front_overhang")
    );
}

mod worlds_and_events {
    use super::*;
    use vehicle_sim::obstacles::{Cylinder, ObstacleKind, Obstacles};
    use vehicle_sim::world::{OffroadConfig, TrackConfig};

    fn defender() -> Arc<VehicleModel> {
        Arc::new(VehicleModel::new(VehicleParams::defender110()).unwrap())
    }

    /// The Defender on `world` with the default contact, seeded 1, starting at `speed`.
    fn defender_on(world: World, noise: NoiseModel, speed: f64) -> Sim {
        Sim::new(defender(), Arc::new(world), SimConfig::default(), noise, 1, speed)
    }

    /// An exploration field of side `size` [m].
    fn field(size: f64) -> World {
        FieldConfig {
            size,
            ..FieldConfig::default()
        }
        .build()
    }

    fn terminal(events: &[Event]) -> Option<Event> {
        events.iter().find(|e| e.is_terminal()).cloned()
    }

    /// Pure pursuit on a centreline: road-wheel angle atan(2 L sin α / l_d).
    fn pursuit(sim: &Sim, lookahead: f64) -> f64 {
        let line = sim.world().centreline.as_ref().unwrap();
        let p = sim.state().x.position;
        let (_, _, yaw) = sim.state().x.orientation.to_euler();
        let (s, _) = line.project(p.x, p.y);
        let (tx, ty, _) = line.pose_at(s + lookahead);
        let alpha = (ty - p.y).atan2(tx - p.x) - yaw;
        let l = sim.model().params.geometry.wheelbase;
        (2.0 * l * alpha.sin() / lookahead).atan()
    }

    #[test]
    fn a_lap_of_the_race_track_is_counted() {
        let model = defender();
        let world = Arc::new(TrackConfig::race(3).build().unwrap());
        let length = world.centreline.as_ref().unwrap().length;
        let mut sim = noiseless(model.clone(), world);
        let ratio = model.params.steering.ratio;
        let mut lap = None;
        for _ in 0..(2.0 * length / 7.0 / 0.01) as usize {
            let steer = pursuit(&sim, 8.0) * ratio;
            let r = sim.step(Action::SteerSpeed { steer, speed: 7.0 });
            assert_eq!(terminal(&r.events), None, "at t = {:.1}", sim.state().time);
            if let Some(Event::LapCompleted { lap: n, time }) =
                r.events.iter().find(|e| matches!(e, Event::LapCompleted { .. }))
            {
                lap = Some((*n, *time));
                break;
            }
        }
        let (n, time) = lap.expect("one lap completes");
        assert_eq!(n, 1);
        // About the lap length at 7 m/s (plus the launch).
        assert!(
            (time - length / 7.0).abs() < 0.15 * length / 7.0,
            "lap of {length:.0} m in {time:.1} s"
        );
    }

    #[test]
    fn leaving_the_field_is_out_of_bounds() {
        let mut sim = defender_on(field(30.0), NoiseModel::none(), 8.0);
        let r = sim.run(
            Action::SteerSpeed {
                steer: 0.0,
                speed: 8.0,
            },
            5.0,
        );
        assert_eq!(terminal(&r.events), Some(Event::OutOfBounds));
        // The front of the body (2.2 m ahead of the CG) crossed x = 15 m.
        assert!(sim.state().x.position.x > 12.0 && sim.state().x.position.x < 13.5);
    }

    #[test]
    fn hitting_a_pillar_is_a_collision() {
        let mut w = FieldConfig::default().build();
        w.obstacles = Obstacles::new(vec![Cylinder {
            x: 12.0,
            y: 0.3,
            radius: 0.12,
            height: 1.2,
            kind: ObstacleKind::Pillar,
        }]);
        let mut sim = defender_on(w, NoiseModel::none(), 5.0);
        let r = sim.run(
            Action::SteerSpeed {
                steer: 0.0,
                speed: 5.0,
            },
            4.0,
        );
        assert_eq!(terminal(&r.events), Some(Event::Collision(ObstacleKind::Pillar)));
    }

    #[test]
    fn an_upside_down_vehicle_has_rolled_over() {
        let mut sim = defender_on(FieldConfig::default().build(), NoiseModel::none(), 0.0);
        sim.state_mut().x.orientation = vehicle_sim::Quat::from_euler(1.5, 0.0, 0.0);
        let r = sim.step(pedals(0.0, 0.0));
        assert_eq!(terminal(&r.events), Some(Event::Rollover));
    }

    #[test]
    fn wheels_lift_then_the_vehicle_rolls_on_a_steep_side_slope() {
        let mut config = SimConfig::default();
        let theta = 50f64.to_radians();
        config.gravity = Vec3::new(0.0, -G * theta.sin(), -G * theta.cos());
        let mut w = FieldConfig::default().build();
        w.terrain = Terrain::flat(1.5);
        let mut sim = Sim::new(defender(), Arc::new(w), config, NoiseModel::none(), 1, 0.0);
        let r = sim.run(pedals(0.0, 1.0), 5.0);
        let lift = r
            .events
            .iter()
            .position(|e| *e == Event::WheelLift)
            .expect("wheel lift");
        let roll = r
            .events
            .iter()
            .position(|e| *e == Event::Rollover)
            .expect("rollover");
        assert!(lift < roll);
    }

    #[test]
    fn throttle_against_the_brakes_is_stuck_after_five_seconds() {
        let mut sim = defender_on(FieldConfig::default().build(), NoiseModel::none(), 0.0);
        let r = sim.run(pedals(1.0, 1.0), 8.0);
        assert_eq!(terminal(&r.events), Some(Event::Stuck));
        assert!((sim.state().time - 5.0).abs() < 0.2, "{}", sim.state().time);
    }

    /// Drives straight at 15 m/s with `noise` and returns, per component, the mean and standard
    /// deviation of (noisy − true) / σ(true): 0 and 1 when the sensor draws what the model says.
    fn standardized_noise(noise: NoiseModel) -> [(f64, f64); 3] {
        let world = Arc::new(
            FieldConfig {
                size: 2000.0,
                ..FieldConfig::default()
            }
            .build(),
        );
        let mut sim = Sim::new(defender(), world, SimConfig::default(), noise, 3, 15.0);
        let mut err = [Vec::new(), Vec::new(), Vec::new()];
        for _ in 0..4000 {
            let r = sim.step(Action::SteerSpeed {
                steer: 0.0,
                speed: 15.0,
            });
            let o = r.observation;
            for (d, e) in err.iter_mut().enumerate() {
                e.push((o.noisy[d] - o.true_state[d]) / noise.std(d, o.true_state[d]));
            }
        }
        err.map(|e| {
            let m = e.iter().sum::<f64>() / e.len() as f64;
            let sd = (e.iter().map(|v| (v - m).powi(2)).sum::<f64>() / e.len() as f64).sqrt();
            (m, sd)
        })
    }

    #[test]
    fn observation_noise_is_the_papers_additive_model() {
        // The authors' sensor noise: σ = (0.6 m/s, 0.3 m/s, 0.06 rad/s), whatever the value.
        let paper = NoiseModel::paper();
        assert_eq!(
            paper,
            NoiseModel::Additive {
                std: [0.6, 0.3, 0.06]
            }
        );
        assert_eq!(paper.std(0, 15.0), 0.6);
        assert_eq!(paper.std(0, 0.0), 0.6);
        for (k, (m, sd)) in standardized_noise(paper).into_iter().enumerate() {
            assert!(
                m.abs() < 0.05 && (sd - 1.0).abs() < 0.05,
                "component {k}: standardized noise mean {m:.3}, sd {sd:.3}"
            );
        }
    }

    #[test]
    fn proportional_noise_is_ten_percent_with_a_floor() {
        let noise = NoiseModel::ten_percent_of_value();
        assert!((noise.std(0, 15.0) - 1.51).abs() < 1e-12);
        // v_x and v_y: r is near zero driving straight, where the floor alone is too small for
        // 4000 draws to pin the ratio down through the true state's own wobble.
        for (k, (m, sd)) in standardized_noise(noise).into_iter().enumerate().take(2) {
            assert!(
                m.abs() < 0.05 && (sd - 1.0).abs() < 0.05,
                "component {k}: standardized noise mean {m:.3}, sd {sd:.3}"
            );
        }
    }

    #[test]
    fn noise_models_read_back_tagged_and_bad_numbers_are_named() {
        for noise in [NoiseModel::paper(), NoiseModel::ten_percent_of_value()] {
            let text = serde_json::to_string(&noise).unwrap();
            assert_eq!(
                serde_json::from_str::<NoiseModel>(&text).unwrap(),
                noise,
                "{text}"
            );
        }
        let additive: NoiseModel =
            serde_json::from_str(r#"{"kind": "additive", "std": [0.6, 0.3, 0.06]}"#).unwrap();
        assert_eq!(additive, NoiseModel::paper());
        assert!(serde_json::from_str::<NoiseModel>(r#"{"kind": "additive", "fraction": 0.1}"#).is_err());
        assert!(NoiseModel::paper().problem(100.0).is_none());
        let huge = NoiseModel::Proportional {
            fraction: 1e30,
            floor: 0.0,
        };
        assert!(huge.problem(100.0).unwrap().contains("fraction"));
        let negative = NoiseModel::Additive {
            std: [0.6, -0.3, 0.06],
        };
        assert!(negative.problem(100.0).unwrap().contains("std"));
    }

    #[test]
    fn commonroad_inputs_set_acceleration_and_steering_rate() {
        let model = VehicleModel::new(VehicleParams::commonroad(2).unwrap()).unwrap();
        let world = flat_world(1.0);
        let mut s = VehicleState::at_rest(&model, 0.0, 0.0, 0.0, 0.0, 10.0);
        hold(
            &model,
            &world,
            &mut s,
            Action::CommonRoad {
                steer_rate: 0.05,
                accel: 2.0,
            },
            100,
        );
        // 1 s at 2 m/s² (minus rolling losses and a 10 ms torque lag); δ = 0.05 rad.
        assert!(
            (s.x.velocity.norm() - 12.0).abs() < 0.15,
            "speed {}",
            s.x.velocity.norm()
        );
        assert!((s.x.steer - 0.05).abs() < 1e-3, "steer {}", s.x.steer);
        hold(
            &model,
            &world,
            &mut s,
            Action::CommonRoad {
                steer_rate: 5.0,
                accel: -3.0,
            },
            300,
        );
        // Steering rate limited to CommonRoad's 0.4 rad/s: +1.2 rad demanded is capped at 1.066.
        assert!((s.x.steer - 1.066).abs() < 1e-9);
    }

    #[test]
    fn offroad_course_has_a_route_five_scenarios_obstacles_in_m_and_a_clear_start() {
        let cfg = OffroadConfig::default();
        let w = cfg.build();
        assert_eq!(w.map.value(w.spawn.x, w.spawn.y), 0.0);
        let route = w.centreline.as_ref().unwrap();
        assert!(!route.closed);
        // Along x it is the configured length (S-bends, when configured, add arc).
        assert!((route.points.last().unwrap().0 - cfg.length()).abs() < 1e-9);
        assert!(
            (0.0..2.0).contains(&(route.length - cfg.length())),
            "{} vs {}",
            route.length,
            cfg.length()
        );
        // M is free along the centreline (but where an obstacle stands on it) and forbidden
        // beyond the edges.
        let obstacle_near = |x: f64, y: f64| {
            w.obstacles
                .cylinders
                .iter()
                .any(|c| (c.x - x).hypot(c.y - y) < c.radius + cfg.obstacle_margin + 0.5)
        };
        let mut at = 2.0;
        while at < route.length - 2.0 {
            let (x, y, h) = route.pose_at(at);
            if !obstacle_near(x, y) {
                assert_eq!(w.map.value(x, y), 0.0, "centreline at s = {at:.1}");
            }
            for side in [-1.0, 1.0] {
                let (ox, oy) = (x - side * 8.5 * h.sin(), y + side * 8.5 * h.cos());
                assert_eq!(w.map.value(ox, oy), 1.0, "beyond the edge at s = {at:.1}");
                assert!(!w.inside(ox, oy));
            }
            at += 1.0;
        }
        // Every scenario's relief is on the route and high where it says: the course less its
        // flattened self (the same undulation, no relief) is the relief alone.
        let flat = cfg.flattened();
        assert!(flat.relief().is_empty());
        let fw = flat.build();
        assert_eq!(fw.obstacles, w.obstacles);
        let relief_at = |x: f64, y: f64| w.terrain.height(x, y) - fw.terrain.height(x, y);
        let relief = cfg.relief();
        assert_eq!(cfg.scenarios.len(), 5);
        for r in &relief {
            if let Some(b) = &r.bump {
                let h = relief_at(b.x, b.y);
                assert!((h - b.height).abs() < 0.01, "{:?}: {h:.3} m at its top", r.class);
            }
        }
        let highest = relief.iter().map(|r| r.height).fold(0.0, f64::max);
        assert!((highest - 1.2).abs() < 1e-9);
        // The ridge of #2 spans the whole width, falling by less than 10 % at the edges.
        let ridge = relief.iter().find(|r| r.scenario == 1).unwrap().bump.unwrap();
        for offset in [-8.0, 0.0, 8.0] {
            let h = relief_at(ridge.x, ridge.y + offset);
            assert!(h > 0.9 * 0.35, "ridge {h:.3} m at {offset} m");
        }
        // Away from the relief the two are the same ground.
        assert!(relief_at(5.0, 0.0).abs() < 1e-9);
        for c in &w.obstacles.cylinders {
            assert_eq!(w.map.value(c.x, c.y), 1.0, "{:?} is not in M", c.kind);
        }
        assert_eq!(w.obstacles.cylinders.len(), 4 + 20 + 12 + 8);
        // A patch ahead of the start sees the terrain, heading-aligned.
        let e = w.elevation.as_ref().unwrap();
        let mut patch = vec![0.0f32; 32 * 32];
        e.patch(w.spawn.x as f32, w.spawn.y as f32, 0.0, 32, 0.1, &mut patch);
        assert!(patch.iter().all(|v| v.is_finite()));
        // The 1:5 course is five times smaller with a finer grid.
        let small = cfg.scaled(0.2).build();
        let line = small.centreline.as_ref().unwrap();
        assert!((line.length - 0.2 * route.length).abs() < 0.2);
    }

    #[test]
    fn elevation_patches_are_heading_aligned() {
        // A single 0.5 m bump 1 m ahead of the vehicle at 30° heading.
        let yaw = 30f64.to_radians();
        let mut w = FieldConfig::default().build();
        w.terrain = Terrain {
            layers: vec![Layer::Bumps(vec![Bump {
                x: yaw.cos(),
                y: yaw.sin(),
                radius: 0.5,
                height: 0.5,
                stretch: 1.0,
            }])],
            mu: 0.7,
        };
        w.build_elevation(-5.0, -5.0, 5.0, 5.0, 0.1);
        let e = w.elevation.as_ref().unwrap();
        let mut patch = vec![0.0f32; 32 * 32];
        e.patch(0.0, 0.0, yaw as f32, 32, 0.1, &mut patch);
        // Row index runs from behind to ahead; the peak is 1 m ahead: row 15.5 + 10, centre column.
        let (best, _) = patch
            .iter()
            .enumerate()
            .fold((0, f32::MIN), |b, (i, &v)| if v > b.1 { (i, v) } else { b });
        let (row, col) = (best / 32, best % 32);
        assert!(
            (row as i32 - 25).abs() <= 1 && (col as i32 - 15).abs() <= 1,
            "peak at row {row}, column {col}"
        );
    }

    #[test]
    fn the_robot_drives_its_scaled_race_track() {
        let model = Arc::new(VehicleModel::new(VehicleParams::autorally()).unwrap());
        let world = Arc::new(TrackConfig::race(3).scaled(0.2).build().unwrap());
        let mut sim = noiseless(model.clone(), world);
        let ratio = model.params.steering.ratio;
        for _ in 0..2000 {
            let steer = pursuit(&sim, 1.6) * ratio;
            let r = sim.step(Action::SteerSpeed { steer, speed: 2.5 });
            assert_eq!(terminal(&r.events), None, "at t = {:.1}", sim.state().time);
        }
    }
}

/// The CommonRoad mode maps CommonRoad's multi-body model: its acceleration constraint, its
/// brake torque m·R_w·|a|, its whole-vehicle yaw inertia, lag-free actuators and the symmetric
/// tyre of the validation data.
mod commonroad_mode {
    use super::*;
    use vehicle_sim::params::MagicFormula;
    use vehicle_sim::sim::commonroad_acceleration;

    fn validation_model() -> VehicleModel {
        VehicleModel::new(
            VehicleParams::commonroad(2)
                .unwrap()
                .with_symmetric_tire()
                .without_actuator_lags(),
        )
        .unwrap()
    }

    #[test]
    fn the_acceleration_constraint_is_commonroads() {
        let p = VehicleParams::commonroad(2).unwrap();
        // Vehicle 2: a_max 11.5 m/s², v_S 7.319 m/s, speeds −13.6…50.8 m/s.
        assert_eq!(commonroad_acceleration(&p, 5.0, 20.0), 11.5);
        assert!((commonroad_acceleration(&p, 15.0, 6.18) - 11.5 * 7.319 / 15.0).abs() < 1e-12);
        assert_eq!(commonroad_acceleration(&p, 15.0, 3.0), 3.0);
        assert_eq!(commonroad_acceleration(&p, 15.0, -20.0), -11.5);
        assert_eq!(commonroad_acceleration(&p, 50.8, 1.0), 0.0);
        assert_eq!(commonroad_acceleration(&p, -13.6, -1.0), 0.0);
        // Driven: 1 s of +0.63 g from 15 m/s gains what the constant-power limit allows,
        // ∫ a_max v_S / v dt, v(1 s) = √(v0² + 2 a_max v_S) = 19.8 m/s (MB: 19.6).
        let model = validation_model();
        let world = flat_world(1.0);
        let mut s = VehicleState::at_rest(&model, 0.0, 0.0, 0.0, 0.0, 15.0);
        let accel = Action::CommonRoad {
            steer_rate: 0.0,
            accel: 0.63 * G,
        };
        hold(&model, &world, &mut s, accel, 100);
        let want = (15.0f64 * 15.0 + 2.0 * 11.5 * 7.319).sqrt();
        assert!(
            (s.x.velocity.x - want).abs() < 0.25,
            "{} vs {want}",
            s.x.velocity.x
        );
    }

    #[test]
    fn braking_applies_m_r_w_a() {
        // −5 m/s² for 0.5 s from 15 m/s: 2.5 m/s less (rolling resistance is 0 in these
        // presets; the tyres' slip takes a little of the first steps).
        let model = validation_model();
        let world = flat_world(1.0);
        let mut s = VehicleState::at_rest(&model, 0.0, 0.0, 0.0, 0.0, 15.0);
        let brake = Action::CommonRoad {
            steer_rate: 0.0,
            accel: -5.0,
        };
        hold(&model, &world, &mut s, brake, 50);
        let dv = 15.0 - s.x.velocity.x;
        assert!((dv - 2.5).abs() < 0.1, "Δv {dv}");
    }

    #[test]
    fn the_whole_vehicles_yaw_inertia_is_commonroads_i_z() {
        // I_z of parameters_vehicle{1,2,3}.yaml.
        for (id, iz) in [
            (1, 1538.8533713561394),
            (2, 1791.5995300122856),
            (3, 2473.1176915564442),
        ] {
            let model = VehicleModel::new(VehicleParams::commonroad(id).unwrap()).unwrap();
            let got = model.yaw_inertia();
            assert!((got - iz).abs() < 1e-9 * iz, "vehicle {id}: {got} vs {iz}");
        }
    }

    #[test]
    fn without_lags_the_actuators_follow_their_commands_at_once() {
        let world = flat_world(1.0);
        let dv = |model: &VehicleModel| {
            let mut s = VehicleState::at_rest(model, 0.0, 0.0, 0.0, 0.0, 15.0);
            let brake = Action::CommonRoad {
                steer_rate: 0.0,
                accel: -5.0,
            };
            hold(model, &world, &mut s, brake, 10);
            15.0 - s.x.velocity.x
        };
        let lagged = VehicleModel::new(VehicleParams::commonroad(2).unwrap().with_symmetric_tire()).unwrap();
        let (fast, slow) = (dv(&validation_model()), dv(&lagged));
        // A 20 ms first-order lag loses a·τ = 0.1 m/s over the first 0.1 s.
        assert!(fast - slow > 0.06 && fast - slow < 0.14, "{fast} vs {slow}");
        assert!(matches!(
            validation_model().params.powertrain,
            vehicle_sim::params::Powertrain::Direct { drive_lag, .. } if drive_lag == 0.0
        ));
    }

    #[test]
    fn the_symmetric_tyre_runs_straight() {
        let mf = MagicFormula::commonroad().symmetric();
        let offsets = [
            mf.p_hx1, mf.p_vx1, mf.p_hy1, mf.p_hy3, mf.p_vy1, mf.p_vy3, mf.r_hx1, mf.r_hy1, mf.r_vy1,
            mf.r_vy3,
        ];
        assert!(offsets.iter().all(|v| *v == 0.0));
        let world = flat_world(1.0);
        let drift = |model: &VehicleModel| {
            let mut s = VehicleState::at_rest(model, 0.0, 0.0, 0.0, 0.0, 15.0);
            let coast = Action::CommonRoad {
                steer_rate: 0.0,
                accel: 0.0,
            };
            hold(model, &world, &mut s, coast, 100);
            s.x.position.y.abs()
        };
        let asymmetric = VehicleModel::new(VehicleParams::commonroad(2).unwrap()).unwrap();
        assert!(
            drift(&validation_model()) < 1e-6,
            "{}",
            drift(&validation_model())
        );
        assert!(
            drift(&asymmetric) > 1e-4,
            "the offsets pull: {}",
            drift(&asymmetric)
        );
    }
}

/// The 1:5 robot of Q4 in both domains, checked before it is trusted.
mod robot {
    use super::*;
    use vehicle_sim::tire::{TireInput, forces};

    /// At 15 km/h and a road-wheel angle δ = 0.05 rad (a_y ≈ 0.15 g), the robot circles on the
    /// radius the steady-state bicycle predicts, R = (L + K v²)/δ, within 10 % — K from the
    /// Magic Formula's cornering stiffness at the static loads (MF), 0 for the Coulomb contact
    /// whose lateral force is stiff below v_ε.
    #[test]
    fn the_robot_circles_on_the_steady_state_bicycle_radius_in_both_domains() {
        let world = flat_world(0.9);
        let v = 15.0 / 3.6;
        let delta = 0.05;
        for params in [VehicleParams::autorally(), VehicleParams::autorally_coulomb()] {
            let model = VehicleModel::new(params.clone()).unwrap();
            let l = params.geometry.wheelbase;
            let k = match &params.tire.model {
                TireModel::MagicFormula(mf) => {
                    let loads = model.static_wheel_loads();
                    let (a, _) = params.total_cg();
                    let cf = 2.0 * cornering_stiffness(mf, loads[0]);
                    let cr = 2.0 * cornering_stiffness(mf, loads[2]);
                    model.total_mass() / l * ((l - a) / cf - a / cr)
                }
                TireModel::Coulomb { .. } => 0.0,
            };
            let predicted = (l + k * v * v) / delta;
            let r = steady_yaw_rate(&model, &world, delta, v);
            let radius = v / r;
            assert_rel(radius, predicted, 0.10, &format!("{} radius [m]", params.name));
        }
    }

    /// The Coulomb contact's force never exceeds μ·F_z and reaches it once the patch slides
    /// faster than v_ε, whatever the direction of the slide.
    #[test]
    fn the_coulomb_domain_saturates_lateral_force_at_mu_fz() {
        let p = VehicleParams::autorally_coulomb().tire;
        let (fz, mu) = (55.0, 0.9);
        for vy in [0.01, 0.05, 0.2, 1.0, 5.0] {
            let (fx, fy) = forces(
                &p,
                &TireInput {
                    fz,
                    mu,
                    slip_velocity_x: 0.0,
                    slip_velocity_y: vy,
                    speed: 4.0,
                    ..Default::default()
                },
            );
            let f = fx.hypot(fy);
            assert!(f <= mu * fz * (1.0 + 1e-9), "vy {vy}: {f} > μF_z");
            if vy >= 0.05 {
                assert!(
                    (fy.abs() - mu * fz).abs() < 1e-6 * mu * fz,
                    "vy {vy}: |F_y| {} vs μF_z {}",
                    fy.abs(),
                    mu * fz
                );
            } else {
                assert!(fy.abs() < mu * fz, "below v_ε the force is not yet saturated");
            }
        }
    }
}

/// A simulator of `model` in `world` without sensor noise (seed 1, no start delay).
fn noiseless(model: Arc<VehicleModel>, world: Arc<World>) -> Sim {
    Sim::new(model, world, SimConfig::default(), NoiseModel::none(), 1, 0.0)
}

/// Straight ahead with the given throttle and brake pedals.
fn pedals(throttle: f64, brake: f64) -> Action {
    Action::SteerPedals {
        steer: 0.0,
        throttle,
        brake,
    }
}
