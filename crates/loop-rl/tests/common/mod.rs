//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::collections::HashMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

use loop_rl::agents::{Agent, Transition};
use loop_rl::report::Row;

/// Wraps an agent and raises the stop flag when the loop reaches `stop_at`.
pub struct StopAt<'a> {
    pub inner: Box<dyn Agent>,
    pub stop_at: usize,
    pub flag: &'a AtomicBool,
}

impl Agent for StopAt<'_> {
    fn metric_columns(&self) -> Vec<&'static str> {
        self.inner.metric_columns()
    }
    fn act(
        &mut self,
        obs: &[f64],
        step: usize,
        new: bool,
        action: &mut [f32],
    ) -> loop_rl::Result<()> {
        if step + 1 == self.stop_at {
            self.flag.store(true, Ordering::SeqCst);
        }
        self.inner.act(obs, step, new, action)
    }
    fn act_eval(&mut self, obs: &[f64], new: bool, action: &mut [f32]) -> loop_rl::Result<()> {
        self.inner.act_eval(obs, new, action)
    }
    fn extra_evaluations(&self) -> Vec<&'static str> {
        self.inner.extra_evaluations()
    }
    fn act_eval_extra(
        &mut self,
        which: usize,
        obs: &[f64],
        new: bool,
        action: &mut [f32],
    ) -> loop_rl::Result<()> {
        self.inner.act_eval_extra(which, obs, new, action)
    }
    fn observe(&mut self, t: &Transition<'_>) -> loop_rl::Result<()> {
        self.inner.observe(t)
    }
    fn take_metrics(&mut self) -> Row {
        self.inner.take_metrics()
    }
    fn save(&self, dir: &Path, with_buffer: bool) -> loop_rl::Result<()> {
        self.inner.save(dir, with_buffer)
    }
    fn load(&mut self, dir: &Path, with_buffer: bool) -> loop_rl::Result<()> {
        self.inner.load(dir, with_buffer)
    }
}

/// metrics.csv without the wall-clock columns.
pub fn seeded_metrics(dir: &Path) -> Vec<String> {
    let csv = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let keep: Vec<usize> = (0..header.len())
        .filter(|i| !loop_rl::train::online::WALL_CLOCK_COLUMNS.contains(&header[*i]))
        .collect();
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            keep.iter().map(|i| cells[*i]).collect::<Vec<_>>().join(",")
        })
        .collect()
}

/// metrics.csv as one map per row (empty cells are left out).
pub fn metrics(dir: &Path) -> Vec<HashMap<String, f64>> {
    let csv = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines
        .map(|l| {
            header
                .iter()
                .zip(l.split(','))
                .filter_map(|(h, v)| v.parse::<f64>().ok().map(|v| (h.clone(), v)))
                .collect()
        })
        .collect()
}
