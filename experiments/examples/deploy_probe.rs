//! Drives one saved model around the deployment track and prints the trace every second:
//! `cargo run --release -p experiments --example deploy_probe -- MODEL.json [OVERRIDES.json]`.

use experiments::config::ExperimentConfig;
use experiments::phases::deploy::drive_track;
use std::sync::Arc;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let model = penn::Penn::load(std::path::Path::new(&args[1]))?;
    let overrides = match args.get(2) {
        Some(p) => Some(serde_json::from_str(&std::fs::read_to_string(p)?)?),
        None => None,
    };
    let cfg = ExperimentConfig::resolve("quick", overrides.as_ref())?;
    let world = Arc::new(cfg.deploy.track.build()?);
    let line = world.centreline.as_ref().expect("a track");
    println!("track length {:.0} m", line.length);
    let run = drive_track(&cfg, &model, world.clone(), 1, 7)?;
    let quiet = std::env::var("PROBE_QUIET").is_ok();
    for s in run
        .samples
        .iter()
        .step_by(std::env::var("PROBE_EVERY").map_or(10, |v| v.parse().unwrap()))
        .filter(|_| !quiet)
    {
        let (a, d) = line.project(s.p[0] as f64, s.p[1] as f64);
        println!(
            "t {:5.1}  v ({:6.2} {:5.2} {:5.2})  u ({:6.2} {:5.2})  p ({:7.1} {:7.1})  s {:6.1} d {:5.2}  cost {:8.0} ess {:6.1}",
            s.t, s.truth[0], s.truth[1], s.truth[2], s.u[0], s.u[1], s.p[0], s.p[1], a, d, s.min_cost, s.ess
        );
    }
    let n = run.samples.len() as f64;
    let speed = run.samples.iter().map(|s| s.speed()).sum::<f64>() / n;
    let dsteer = run
        .samples
        .windows(2)
        .map(|w| (w[1].u[0] - w[0].u[0]).abs() as f64)
        .sum::<f64>()
        / n;
    let ess = run.samples.iter().map(|s| s.ess as f64).sum::<f64>() / n;
    let (s_end, _) = line.project(run.last.p[0] as f64, run.last.p[1] as f64);
    println!(
        "{:?}, laps {:?}, {:.1} s, end at s = {s_end:.0} m, mean speed {speed:.2} m/s, mean |Δδ| {dsteer:.3} rad, mean ESS {ess:.1}",
        run.ending, run.laps, run.last.t
    );
    Ok(())
}
