//! The last model's laps (the paper's Fig. direct_inference (a): "our method at 300 iterations
//! for driving 10 laps"): per exploration cell, how many of the requested consecutive laps its
//! last model completed, at what speed, and how the drive ended; `deploy/laps.csv` and the
//! REPORT's table.

use super::distance_along;
use crate::drive::Run;
use crate::render::markdown::table;
use mppi::strategy::Exploration;
use std::fmt::Write as _;
use vehicle_sim::World;

/// What one last model's laps show.
#[derive(Clone, Debug, PartialEq)]
pub struct LastLaps {
    /// Seed of the exploration cell.
    pub seed: u64,
    /// Its method.
    pub method: Exploration,
    /// Laps asked for.
    pub requested: usize,
    /// Laps completed (consecutive: a drive ends when the vehicle leaves the track).
    pub completed: usize,
    /// Distance driven along the centreline, in laps.
    pub driven: f64,
    /// Lap length / mean lap time over the completed laps [m/s].
    pub mean_lap_speed: Option<f64>,
    /// Every completed lap's time [s].
    pub lap_times: Vec<f64>,
    /// How the drive ended (`Laps` when every lap was completed).
    pub ending: String,
}

impl LastLaps {
    /// The numbers of `run`, the laps of the last model of (`seed`, `method`).
    pub fn of(world: &World, seed: u64, method: Exploration, requested: usize, run: &Run) -> Self {
        let length = world.centreline.as_ref().expect("a track").length;
        let along = distance_along(world, run.samples.iter().chain(std::iter::once(&run.last)));
        let mean_time = (!run.laps.is_empty()).then(|| run.laps.iter().sum::<f64>() / run.laps.len() as f64);
        LastLaps {
            seed,
            method,
            requested,
            completed: run.laps.len(),
            driven: (along.last().copied().unwrap_or(0.0) / length).max(0.0),
            mean_lap_speed: mean_time.map(|t| length / t),
            lap_times: run.laps.clone(),
            ending: run.ending.name().to_string(),
        }
    }
}

/// `deploy/laps.csv`: one row per exploration cell's last model (lap times `;`-separated).
pub fn csv(laps: &[LastLaps]) -> String {
    let mut s = String::from("seed,method,requested,completed,driven_laps,mean_lap_speed,lap_times,ending\n");
    for l in laps {
        let times: Vec<String> = l.lap_times.iter().map(|t| format!("{t:.2}")).collect();
        let _ = writeln!(
            s,
            "{},{},{},{},{:.3},{},{},{}",
            l.seed,
            l.method.name(),
            l.requested,
            l.completed,
            l.driven,
            l.mean_lap_speed.map_or(String::new(), |v| format!("{v:.3}")),
            times.join(";"),
            l.ending
        );
    }
    s
}

/// The REPORT's table: per method the laps completed of those asked for over every seed, the
/// mean lap speed of the completed laps, and each seed's count.
pub fn markdown(laps: &[LastLaps], methods: &[Exploration], target_speed: f64) -> String {
    let mut m = String::new();
    let Some(requested) = laps.first().map(|l| l.requested) else {
        return m;
    };
    let _ = writeln!(
        m,
        "\n### The last model's {requested} laps\n\n\
         The paper's Fig. direct_inference (a) shows Ours at 300 iterations driving 10 laps. Here the last model of every method and seed \
         drives {requested} consecutive laps (the drive ends when it leaves the track); its one-lap trial above is the first of them. \
         Mean lap speed is the lap length over the mean time of the completed laps (target {target_speed:.1} m/s); \
         `deploy/laps.csv` has every lap time.\n"
    );
    let rows = methods.iter().filter_map(|&method| {
        let mine: Vec<&LastLaps> = laps.iter().filter(|l| l.method == method).collect();
        if mine.is_empty() {
            return None;
        }
        let completed: usize = mine.iter().map(|l| l.completed).sum();
        // Pooled over seeds: the distance of every completed lap over their total time.
        let time = |l: &LastLaps| l.lap_times.iter().sum::<f64>();
        let total: f64 = mine.iter().map(|l| time(l)).sum();
        let distance: f64 = mine
            .iter()
            .filter_map(|l| l.mean_lap_speed.map(|v| v * time(l)))
            .sum();
        let speed = if completed == 0 {
            "–".to_string()
        } else {
            format!("{:.2}", distance / total)
        };
        let per_seed: Vec<String> = mine
            .iter()
            .map(|l| format!("seed {}: {}/{} ({})", l.seed, l.completed, l.requested, l.ending))
            .collect();
        let all = mine.iter().filter(|l| l.completed == l.requested).count();
        Some(vec![
            method.name().to_string(),
            format!("{completed}/{}", mine.len() * requested),
            format!("{all}/{}", mine.len()),
            speed,
            per_seed.join("; "),
        ])
    });
    table(
        &mut m,
        &[
            "Method",
            "Laps completed",
            "Seeds with every lap",
            "Mean lap speed [m/s]",
            "Per seed (how it ended)",
        ]
        .map(String::from),
        rows,
    );
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drive::{Ending, Sample};
    use vehicle_sim::world::TrackConfig;

    /// Two laps driven on the centreline, 0.1 s apart per sample.
    fn two_laps(world: &World) -> Run {
        let line = world.centreline.as_ref().unwrap();
        let samples: Vec<Sample> = (0..2000)
            .map(|k| {
                let s = (k as f64 * 2.0 * line.length / 2000.0) % line.length;
                let (x, y, _) = line.pose_at(s);
                Sample {
                    p: [x as f32, y as f32],
                    ..Sample::default()
                }
            })
            .collect();
        let last = samples[1999];
        Run {
            samples,
            last,
            laps: vec![100.0, 80.0],
            lap_steps: vec![1000, 2000],
            ending: Ending::Laps,
        }
    }

    #[test]
    fn laps_count_their_speed_and_the_table_pools_the_seeds() {
        let world = TrackConfig::race(0).build().unwrap();
        let length = world.centreline.as_ref().unwrap().length;
        let run = two_laps(&world);
        let l = LastLaps::of(&world, 3, Exploration::Ours, 2, &run);
        assert_eq!((l.completed, l.ending.as_str()), (2, "Laps"));
        assert!((l.mean_lap_speed.unwrap() - length / 90.0).abs() < 1e-9);
        assert!((l.driven - 2.0).abs() < 0.01, "{}", l.driven);
        let mut short = l.clone();
        (short.seed, short.completed, short.lap_times, short.mean_lap_speed) =
            (4, 1, vec![90.0], Some(length / 90.0));
        short.ending = "OutOfBounds".into();
        let text = markdown(&[l.clone(), short], &[Exploration::Us, Exploration::Ours], 12.5);
        let row = text.lines().find(|r| r.starts_with("| Ours")).unwrap();
        assert!(row.contains("| 3/4 | 1/2 |"), "{row}");
        assert!(row.contains(&format!("{:.2}", length / 90.0)), "{row}");
        assert!(!text.contains("| US"), "no laps, no row");
        let rows = csv(&[l]);
        assert!(
            rows.lines().nth(1).unwrap().ends_with(",100.00;80.00,Laps"),
            "{rows}"
        );
    }
}
