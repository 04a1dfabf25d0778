//! What a bench figure's repetitions spread over, and what else the machine did meanwhile:
//! every timed figure is the median of its runs with the fastest beside it, and the bench
//! reports the CPU the other processes used while it ran (a noisy run says so).

use crate::analysis::stats::median;
use serde_json::{Map, Value, json};
use std::time::Instant;

/// Wall times [s] of the runs of one figure.
#[derive(Clone, Debug)]
pub struct Spread(Vec<f64>);

impl Spread {
    /// Times `runs` runs of `f` (at least one).
    pub fn of(runs: usize, mut f: impl FnMut()) -> Spread {
        Spread::from(
            (0..runs.max(1))
                .map(|_| {
                    let t = Instant::now();
                    f();
                    t.elapsed().as_secs_f64()
                })
                .collect(),
        )
    }

    /// Times measured elsewhere (at least one).
    pub fn from(times: Vec<f64>) -> Spread {
        assert!(!times.is_empty(), "a spread of no runs");
        Spread(times)
    }

    /// The median run [s].
    pub fn median(&self) -> f64 {
        median(&self.0).expect("at least one finite time")
    }

    /// The fastest run [s].
    pub fn min(&self) -> f64 {
        self.0.iter().copied().fold(f64::INFINITY, f64::min)
    }

    /// Writes `key` = the median × `scale` and `key_min` = the fastest × `scale`.
    pub fn put(&self, out: &mut Map<String, Value>, key: &str, scale: f64) {
        out.insert(key.into(), json!(self.median() * scale));
        out.insert(format!("{key}_min"), json!(self.min() * scale));
    }
}

/// A figure's runs, each beside the FMA peak measured just before it (a short probe), so that a
/// change in the machine's speed while the bench runs (a shared host's clock, another guest)
/// moves a run and its peak together: its share of the peak is the median of each run's share.
#[derive(Clone, Debug)]
pub struct Paired {
    /// The runs' wall times [s].
    pub times: Spread,
    /// The peak [GFLOP/s] measured before each run.
    peaks: Vec<f64>,
}

impl Paired {
    /// `runs` runs (at least one), each `run()` (returning its time [s]) right after `peak()`
    /// (returning the peak [GFLOP/s]).
    pub fn of(runs: usize, mut peak: impl FnMut() -> f64, mut run: impl FnMut() -> f64) -> Paired {
        let (mut times, mut peaks) = (Vec::new(), Vec::new());
        for _ in 0..runs.max(1) {
            peaks.push(peak());
            times.push(run());
        }
        Paired {
            times: Spread::from(times),
            peaks,
        }
    }

    /// The median over the runs of `gflop` / time / the run's peak, in % (`gflop` the work of
    /// one run in GFLOP).
    pub fn pct_of_peak(&self, gflop: f64) -> f64 {
        let shares: Vec<f64> = self
            .times
            .0
            .iter()
            .zip(&self.peaks)
            .map(|(t, p)| 100.0 * gflop / t / p)
            .collect();
        median(&shares).expect("at least one finite share")
    }

    /// The median of the peaks measured beside the runs [GFLOP/s].
    pub fn peak(&self) -> f64 {
        median(&self.peaks).expect("at least one finite peak")
    }
}

/// CPU time counters at one moment: the machine's busy and total jiffies (`/proc/stat`) and
/// this process's own (`/proc/self/stat`, every thread), all in clock ticks.
#[derive(Clone, Copy, Debug)]
pub struct CpuCounters {
    busy: u64,
    total: u64,
    own: u64,
}

impl CpuCounters {
    /// Reads the counters now; `None` where `/proc` does not have them (not Linux).
    pub fn now() -> Option<CpuCounters> {
        let stat = std::fs::read_to_string("/proc/stat").ok()?;
        let own = std::fs::read_to_string("/proc/self/stat").ok()?;
        Self::parse(&stat, &own)
    }

    /// The counters from the text of `/proc/stat` and `/proc/self/stat`.
    fn parse(stat: &str, own: &str) -> Option<CpuCounters> {
        let cpu: Vec<u64> = stat
            .lines()
            .find(|l| l.starts_with("cpu "))?
            .split_whitespace()
            .skip(1)
            .filter_map(|x| x.parse().ok())
            .collect();
        // user nice system idle iowait irq softirq steal (guest time is inside user).
        let total: u64 = cpu.iter().take(8).sum();
        let idle = cpu.get(3)? + cpu.get(4).copied().unwrap_or(0);
        // The command name may hold spaces: the fields after its closing parenthesis; utime
        // and stime are the 14th and 15th fields of the line, the 12th and 13th after it.
        let after = &own[own.rfind(')')? + 1..];
        let f: Vec<&str> = after.split_whitespace().collect();
        let own = f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?;
        Some(CpuCounters {
            busy: total - idle,
            total,
            own,
        })
    }

    /// The cores the other processes kept busy on average between `self` and `later` (0 on a
    /// quiet machine; `cores` = the machine's).
    pub fn others_since(&self, later: &CpuCounters, cores: usize) -> f64 {
        let total = later.total.saturating_sub(self.total).max(1) as f64;
        let others = later
            .busy
            .saturating_sub(self.busy)
            .saturating_sub(later.own.saturating_sub(self.own));
        cores as f64 * others as f64 / total
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_median_and_the_fastest_run_are_written_side_by_side() {
        let s = Spread::from(vec![3.0, 1.0, 2.0, 10.0, 2.5]);
        assert_eq!((s.median(), s.min()), (2.5, 1.0));
        let mut out = Map::new();
        s.put(&mut out, "step_ms", 1e3);
        assert_eq!(out["step_ms"], json!(2500.0));
        assert_eq!(out["step_ms_min"], json!(1000.0));
    }

    #[test]
    fn each_run_is_a_share_of_the_peak_measured_before_it() {
        // Runs of 1, 2 and 4 s of 5 GFLOP with the peak at 10, 5 and 1 GFLOP/s: shares of 50,
        // 50 and 125 % (median 50), where the median time over the median peak would say 40 %.
        let (mut peaks, mut times) = ([10.0, 5.0, 1.0].into_iter(), [1.0, 2.0, 4.0].into_iter());
        let p = Paired::of(3, || peaks.next().unwrap(), || times.next().unwrap());
        assert_eq!(p.times.median(), 2.0);
        assert_eq!(p.peak(), 5.0);
        assert!((p.pct_of_peak(5.0) - 50.0).abs() < 1e-12);
    }

    #[test]
    fn other_processes_are_the_busy_time_this_process_did_not_use() {
        // 2 cores, 200 ticks pass: 150 busy, of which this process used 100 → 50 ticks of
        // others = 0.5 core.
        let a = CpuCounters::parse(
            "cpu  100 0 100 800 0 0 0 0 0 0\ncpu0 1 2 3\n",
            "42 (bench (x)) R 1 2 3 4 5 6 7 8 9 10 50 50 0 0",
        )
        .unwrap();
        let b = CpuCounters::parse(
            "cpu  200 0 150 850 0 0 0 0 0 0\n",
            "42 (bench (x)) R 1 2 3 4 5 6 7 8 9 10 120 80 0 0",
        )
        .unwrap();
        assert_eq!((a.busy, a.total, a.own), (200, 1000, 100));
        assert!((a.others_since(&b, 2) - 0.5).abs() < 1e-12);
        let now = CpuCounters::now().expect("Linux has /proc");
        assert!(now.total > 0 && now.busy <= now.total);
    }
}
