//! Trains one PENN on every exploration episode of a results folder (all methods pooled) and
//! saves it: a reference for how far more data takes deployment.
//! `cargo run --release -p experiments --example pooled_model -- RESULTS_DIR OUT.json [EPOCHS]`.

use experiments::config::ExperimentConfig;
use experiments::driver::Run;
use experiments::store::{Store, read_json};
use std::path::Path;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let store = Store::new(Path::new(&args[1]));
    let cfg: ExperimentConfig = read_json(&store.config())?.expect("a config.json");
    let mut data = penn::TransitionDataset::new(&cfg.penn);
    for &m in &cfg.methods {
        for i in 1..=cfg.explore.iterations {
            if let Some(run) = read_json::<Run>(&store.run(m, i))? {
                data.push_episode(&cfg.penn, &run.episode())?;
            }
        }
    }
    println!("{} transitions", data.len());
    let mut model = penn::Penn::new(cfg.penn.clone(), 1)?;
    let train = penn::TrainConfig {
        epochs: args.get(3).map_or(10, |e| e.parse().unwrap()),
        ..cfg.train.clone()
    };
    let report = penn::train(&mut model, &data, &train, |e| {
        println!("epoch {} test nll {:.3}", e.epoch, e.test_nll)
    })?;
    println!("best test nll {:.3}", report.best().test_nll);
    model.save(Path::new(&args[2]))?;
    Ok(())
}
