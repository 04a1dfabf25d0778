//! Runs the deployment-at-speed study's laps for one set of overrides:
//! `speed_probe RESULTS_DIR MODELS(bicycle,pooled,scripted) [OVERRIDES.json]`.
use experiments::config::ExperimentConfig;
use experiments::config::ModelKind;
use experiments::phases::speed::{self, Model};
use experiments::store::{Store, read_json};
use std::sync::Arc;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let store = Store::new(std::path::Path::new(&args[1]));
    let base: ExperimentConfig = read_json(&store.config())?.expect("config.json");
    let cfg = match args.get(3) {
        Some(p) => base.with_overrides(&serde_json::from_str(&std::fs::read_to_string(p)?)?)?,
        None => base.clone(),
    };
    let world = Arc::new(cfg.deploy.track.build()?);
    for name in args[2].split(',') {
        let (kind, model) = match name {
            "bicycle" => (
                ModelKind::Bicycle,
                Model::Bicycle(mppi::DynamicBicycle::new(
                    speed::bicycle_model(&base, &store)?.params,
                )),
            ),
            "pooled" => (
                ModelKind::Pooled,
                Model::Penn(Box::new(speed::pooled_model(&base, &store)?)),
            ),
            _ => (
                ModelKind::Scripted,
                Model::Penn(Box::new(speed::scripted_model(&base, &store, world.clone())?)),
            ),
        };
        let t0 = std::time::Instant::now();
        let t = speed::trial(&cfg, kind, &model, "probe", 0, world.clone())?;
        println!(
            "{:24} done {} lap {:?} prog {:.2} v {:.2} corners {:?} maxβ {:.2} β>0.3 {:.3} |Δδ| {:.3} ess {:.0} {} ({:.0} s)",
            kind.label(),
            t.completed,
            t.lap_time.map(|v| (v * 10.0).round() / 10.0),
            t.progress,
            t.mean_speed,
            t.corner_min_speed
                .iter()
                .map(|v| (v * 10.0).round() / 10.0)
                .collect::<Vec<_>>(),
            t.max_abs_sideslip,
            t.sideslip_fraction,
            t.mean_steer_change,
            t.mean_ess,
            t.ending,
            t0.elapsed().as_secs_f64()
        );
        if std::env::var("TRACE").is_ok() {
            let every = std::env::var("TRACE").unwrap().parse().unwrap_or(20);
            for p in t.trace.iter().step_by(every) {
                println!(
                    "  s {:6.1} v {:5.2} vdes {:5.2} steer {:6.2} off {:5.2}",
                    p[0], p[1], p[2], p[3], p[4]
                );
            }
        }
    }
    Ok(())
}
