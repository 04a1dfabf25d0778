//! The one cell runner every phase runs its cells through: this invocation's shard of them,
//! under `--resume` the finished ones skipped (and counted on the progress bar), the set-up a
//! phase needs done once and only if a cell is left to run, then each cell under its label.

use crate::store::Shard;
use anyhow::Result;
use indicatif::ProgressBar;

/// How an invocation runs a phase's cells: its shard, and whether finished cells are kept.
#[derive(Clone, Copy, Debug)]
pub struct Cells {
    /// The shard of the cells this invocation runs (cell c when c mod N = I).
    pub shard: Shard,
    /// Skip cells whose results exist (`--resume`).
    pub resume: bool,
}

impl Cells {
    /// The cells of `all` in this shard.
    pub fn mine<T: Clone>(&self, all: &[T]) -> Vec<T> {
        all.iter()
            .enumerate()
            .filter(|(c, _)| self.shard.has(*c))
            .map(|(_, x)| x.clone())
            .collect()
    }

    /// Runs this shard's cells of `all`: under `resume` the ones `finished` says are done are
    /// skipped (and the bar advanced past them); if any is left, `setup` runs once (`None`
    /// stops the phase: it has recorded why) and `each` runs every remaining cell under the
    /// bar message `label`, the bar advancing after each. Returns the number of this shard's
    /// cells.
    ///
    /// # Errors
    /// Whatever `finished`, `setup` or `each` report.
    pub fn run<T: Clone, S>(
        &self,
        all: &[T],
        bar: &ProgressBar,
        finished: impl Fn(&T) -> Result<bool>,
        setup: impl FnOnce(&ProgressBar) -> Result<Option<S>>,
        label: impl Fn(&T) -> String,
        mut each: impl FnMut(&mut S, &T) -> Result<()>,
    ) -> Result<usize> {
        let mine = self.mine(all);
        let mut todo = Vec::with_capacity(mine.len());
        for cell in &mine {
            if self.resume && finished(cell)? {
                bar.inc(1);
            } else {
                todo.push(cell.clone());
            }
        }
        if todo.is_empty() {
            return Ok(mine.len());
        }
        let Some(mut state) = setup(bar)? else {
            return Ok(mine.len());
        };
        for cell in &todo {
            bar.set_message(label(cell));
            each(&mut state, cell)?;
            bar.inc(1);
        }
        Ok(mine.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::RefCell;

    fn shard(index: usize, count: usize) -> Shard {
        Shard { index, count }
    }

    #[test]
    fn a_shard_runs_its_cells_and_resume_skips_the_finished_ones() {
        let all: Vec<usize> = (0..7).collect();
        let ran = RefCell::new(Vec::new());
        let setups = RefCell::new(0);
        let cells = Cells {
            shard: shard(1, 3),
            resume: true,
        };
        let bar = ProgressBar::hidden();
        let n = cells
            .run(
                &all,
                &bar,
                |&c| Ok(c == 4),
                |_| {
                    *setups.borrow_mut() += 1;
                    Ok(Some(()))
                },
                |c| format!("cell {c}"),
                |_, &c| {
                    ran.borrow_mut().push(c);
                    Ok(())
                },
            )
            .unwrap();
        assert_eq!(n, 2, "shard 1/3 of 0..7 holds 1 and 4");
        assert_eq!(*ran.borrow(), vec![1]);
        assert_eq!(*setups.borrow(), 1);
        assert_eq!(bar.position(), 2);
    }

    #[test]
    fn nothing_left_runs_no_setup_and_a_refused_setup_runs_no_cell() {
        let all = [0, 1, 2];
        let bar = ProgressBar::hidden();
        let resume = Cells {
            shard: Shard::ALL,
            resume: true,
        };
        let n = resume
            .run(
                &all,
                &bar,
                |_| Ok(true),
                |_| -> Result<Option<()>> { panic!("no cell is left") },
                |_| String::new(),
                |_, _| panic!("no cell is left"),
            )
            .unwrap();
        assert_eq!((n, bar.position()), (3, 3));
        let fresh = Cells {
            shard: Shard::ALL,
            resume: false,
        };
        let n = fresh
            .run(
                &all,
                &ProgressBar::hidden(),
                |_| panic!("not resuming: nothing is asked"),
                |_| Ok(None::<()>),
                |_| String::new(),
                |_, _| panic!("the set-up refused"),
            )
            .unwrap();
        assert_eq!(n, 3);
    }
}
