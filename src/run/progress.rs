//! Progress of a run: a bar on a terminal (runs done, instance-steps/s, ETA), one plain
//! line per 10 % otherwise.

use std::io::IsTerminal;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

pub struct Progress {
    bar: Option<indicatif::ProgressBar>,
    total: u64,
    steps_per_job: u64,
    start: Instant,
    last_decile: Mutex<u64>,
    /// Runs this process did not integrate (resumed from the checkpoint, or copied from
    /// an equal run by engine::repeats): not in the rate.
    pub skipped: AtomicU64,
}

impl Progress {
    pub fn new(total: u64, steps_per_job: u64) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let b = indicatif::ProgressBar::new(total);
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "{bar:30} {pos}/{len} runs  {msg}  ETA {eta}",
                )
                .expect("template"),
            );
            b
        });
        Progress {
            bar,
            total,
            steps_per_job,
            start: Instant::now(),
            last_decile: Mutex::new(0),
            skipped: Default::default(),
        }
    }
    fn rate(&self, done: u64) -> f64 {
        let ran = done.saturating_sub(self.skipped.load(Ordering::Relaxed));
        (ran * self.steps_per_job) as f64 / self.start.elapsed().as_secs_f64().max(1e-9)
    }
    pub fn tick(&self, done: u64) {
        if let Some(b) = &self.bar {
            b.set_position(done);
            b.set_message(format!("{:.2e} instance-steps/s", self.rate(done)));
            return;
        }
        let decile = done * 10 / self.total.max(1);
        let mut last = self.last_decile.lock().expect("progress lock");
        if decile > *last {
            *last = decile;
            let el = self.start.elapsed().as_secs_f64();
            let eta = el * (self.total - done) as f64 / done.max(1) as f64;
            eprintln!(
                "progress: {done}/{} runs ({}%), {:.2e} instance-steps/s, ETA {:.0} s",
                self.total,
                decile * 10,
                self.rate(done),
                eta
            );
        }
    }
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}
