//! The terrain-aware PENN of Q3: its configuration, its training data (Ours' exploration with
//! noise patches), and the rollouts' elevation patches over the simulator's map.

use super::dir;
use crate::config::{ExperimentConfig, SafeMethod};
use crate::drive::{Run, seed_for};
use crate::store::{Store, read_json, write_bytes};
use anyhow::{Context, Result, bail};
use mppi::strategy::Exploration;
use mppi::{PatchSource, PennDynamics, UncertaintyKind, UncertaintyTerm};
use penn::{Episode, MapEncoderConfig, Penn, PennConfig, TrainConfig, TransitionDataset};
use std::path::Path;
use std::sync::Arc;
use vehicle_sim::World;
use vehicle_sim::world::ElevationMap;

/// The heading-aligned patches of a world's elevation map: the rollouts' patch source, the
/// same function as the simulator's elevation sensor ([`Sim::elevation_patch`]).
pub struct ElevationPatches {
    world: Arc<World>,
    cells: usize,
    spacing: f32,
}

impl ElevationPatches {
    /// Patches of `encoder`'s size from `world`'s elevation map.
    ///
    /// # Errors
    /// The world has no elevation map.
    pub fn new(world: Arc<World>, encoder: &MapEncoderConfig) -> Result<Self> {
        anyhow::ensure!(
            world.elevation.is_some(),
            "world `{}` has no elevation map: the terrain-aware PENN needs one",
            world.name
        );
        Ok(ElevationPatches {
            world,
            cells: encoder.patch_cells,
            spacing: encoder.cell_size as f32,
        })
    }

    fn map(&self) -> &ElevationMap {
        self.world.elevation.as_ref().expect("checked in new")
    }
}

impl PatchSource for ElevationPatches {
    fn fill(&self, x: f32, y: f32, yaw: f32, out: &mut [f32]) {
        self.map().patch(x, y, yaw, self.cells, self.spacing, out);
    }
}

/// The terrain-aware PENN's configuration: the run's PENN with the map encoder.
pub fn terrain_config(cfg: &ExperimentConfig) -> PennConfig {
    PennConfig {
        map_encoder: Some(cfg.safe.encoder.clone()),
        ..cfg.penn.clone()
    }
}

/// Ours' exploration episodes from `source` (a results folder; its own `config.json` says how
/// many iterations it ran), as training episodes of the terrain-aware model: the field is flat,
/// so each step's patch is zeros (training replaces it by noise anyway).
///
/// # Errors
/// No configuration or no Ours data in `source`, or a PENN layout other than this run's.
pub fn source_episodes(cfg: &ExperimentConfig, source: &Path) -> Result<Vec<Episode>> {
    let src = Store::new(source);
    let src_cfg: ExperimentConfig = read_json(&src.config())?
        .with_context(|| format!("{} has no config.json: not a results folder", source.display()))?;
    if (
        src_cfg.penn.history,
        src_cfg.penn.dt,
        src_cfg.penn.state_dim,
        src_cfg.penn.action_dim,
    ) != (
        cfg.penn.history,
        cfg.penn.dt,
        cfg.penn.state_dim,
        cfg.penn.action_dim,
    ) {
        bail!(
            "{} was explored with another history window or control period (H = {}, Δt = {} vs H = {}, Δt = {})",
            source.display(),
            src_cfg.penn.history,
            src_cfg.penn.dt,
            cfg.penn.history,
            cfg.penn.dt
        );
    }
    let progress = crate::phases::explore::read_progress(&src_cfg, &src, src_cfg.seed(), Exploration::Ours)?
        .filter(|p| p.finished > 0)
        .with_context(|| {
            format!(
                "{} holds no exploration data of Ours (run `explore --methods Ours` there, or pass --from with a folder that has it)",
                source.display()
            )
        })?;
    let patch = cfg.safe.encoder.patch_len();
    let mut episodes = Vec::with_capacity(progress.finished);
    for i in 1..=progress.finished {
        let run: Run = read_json(&src.run(src_cfg.seed(), Exploration::Ours, i))?.with_context(|| {
            format!(
                "{}: Ours iteration {i} is listed but its episode is missing",
                source.display()
            )
        })?;
        let mut e = run.episode();
        let steps = e.len(cfg.penn.state_dim);
        e.maps = Some(vec![0.0; steps * patch]);
        episodes.push(e);
    }
    Ok(episodes)
}

/// The terrain-aware PENN, trained on Ours' episodes of `source` with N(0, `map_noise_std`²)
/// noise patches (cached in `safe/<file>`; a cached model must carry this run's encoder).
/// `Ok(Err(why))` when the data cannot train a model (too few transitions for the split).
///
/// # Errors
/// As [`source_episodes`]; a cached model without the encoder or of another patch size;
/// diverged training.
pub fn terrain_model(
    cfg: &ExperimentConfig,
    store: &Store,
    source: &Path,
    map_noise_std: f32,
    file: &str,
) -> Result<Result<Penn, String>> {
    let path = dir(store).join(file);
    let want = terrain_config(cfg);
    if path.exists() {
        let model = Penn::load(&path)?;
        match &model.config().map_encoder {
            None => bail!(
                "{} has no map encoder: Q3 needs the terrain-aware PENN (delete the file to retrain)",
                path.display()
            ),
            Some(e) if *e != cfg.safe.encoder => bail!(
                "{}: its encoder reads {}² patches of {} m, the configuration {}² of {} m (delete the file to retrain)",
                path.display(),
                e.patch_cells,
                e.cell_size,
                cfg.safe.encoder.patch_cells,
                cfg.safe.encoder.cell_size
            ),
            Some(_) if *model.config() != want => bail!(
                "{} was trained with another PENN configuration (delete the file to retrain)",
                path.display()
            ),
            Some(_) => return Ok(Ok(model)),
        }
    }
    let episodes = source_episodes(cfg, source)?;
    let data = TransitionDataset::from_episodes(&want, &episodes)?;
    let seed = seed_for(cfg.seed(), "safe-model", 0, 0);
    let mut model = Penn::new(want, seed)?;
    let train = TrainConfig {
        epochs: cfg.safe.train_epochs,
        map_noise_std: Some(map_noise_std),
        seed,
        ..cfg.train.clone()
    };
    match penn::train(&mut model, &data, &train, |_| {}) {
        Ok(_) => {}
        Err(e @ penn::PennError::NotEnoughData(_)) => {
            return Ok(Err(format!(
                "the terrain-aware PENN cannot be trained on {} transitions: {e}",
                data.len()
            )));
        }
        Err(e) => {
            return Err(anyhow::Error::from(e))
                .with_context(|| format!("training the terrain-aware PENN on {} transitions", data.len()));
        }
    }
    write_bytes(&path, &model.to_json())?;
    Ok(Ok(model))
}

/// The rollout dynamics of a method: the terrain-aware PENN over the course's patches,
/// computing uncertainty sampling when the method's term reads it.
///
/// # Errors
/// The model has no encoder, or the world no elevation map.
pub fn dynamics(
    cfg: &ExperimentConfig,
    model: &Penn,
    world: Arc<World>,
    m: &SafeMethod,
) -> Result<PennDynamics> {
    let kind = match m.term {
        UncertaintyTerm::None => UncertaintyKind::None,
        _ => cfg.safe.uncertainty,
    };
    let patches = Arc::new(ElevationPatches::new(world, &cfg.safe.encoder)?);
    Ok(PennDynamics::with_patches(
        model,
        cfg.safe.samples,
        kind,
        cfg.controller.smppi_members,
        patches,
    )?)
}
