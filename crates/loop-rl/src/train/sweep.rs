//! `loop-rl offline sweep`: ARC-offline's hyperparameter grid (appendix C.3: h, 1/η, β_pess, σ,
//! and the authors' action smoothing β) on one trained LOOP-CRR or LOOP-PLAS run. The learner and the ensemble stay fixed; each grid
//! point re-plans a few validation episodes, whose seeds differ from the run's evaluation seeds.
//! Rows are appended to `sweep.csv` as they finish, so a stopped sweep loses nothing and the next
//! call skips the points already there. At the end the best point is evaluated again on the run's
//! own evaluation episodes, next to the base learner, and `sweep.md` ranks every point.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use super::eval::evaluate;
use super::online::build_env;
use super::{RunDir, load_dataset};
use crate::agents::{Learner, LoopOfflineAgent, build_loop_offline};
use crate::config::{Config, Pessimism};
use crate::data::{ReferenceScores, normalised_score};
use crate::error::{Error, IoContext, Result};
use crate::seeding::Seeds;

/// The grid. The defaults are appendix C.3's h, 1/η and β_pess with the authors' σ values
/// (their grid, `train_loop_offline.py`: appendix C.3's σ ∈ {0.01, 0.05, 0.1} cannot give
/// Table 4's σ = 0.4), and no smoothing (the authors' grid also had β ∈ {0, 0.2}: 864 points).
#[derive(Debug, Clone, PartialEq)]
pub struct SweepGrid {
    pub horizon: Vec<usize>,
    /// 1/η, as Table 4 lists it (`planner.temperature` = η).
    pub inv_eta: Vec<f64>,
    pub beta_pess: Vec<f64>,
    pub sigma: Vec<f64>,
    /// `planner.action_smoothing` β.
    pub smoothing: Vec<f64>,
    /// `planner.pessimism`: the statistic β_pess multiplies (default: the appendix's).
    pub pessimism: Vec<Pessimism>,
}

impl Default for SweepGrid {
    fn default() -> Self {
        Self {
            horizon: vec![2, 4, 10],
            inv_eta: vec![0.01, 0.03, 0.1, 1.0, 3.0, 10.0],
            beta_pess: vec![0.0, 0.5, 1.0, 5.0],
            sigma: vec![0.01, 0.05, 0.1, 0.2, 0.4, 0.8],
            smoothing: vec![0.0],
            pessimism: vec![Pessimism::MemberVariance],
        }
    }
}

impl SweepGrid {
    /// Every point, horizon slowest.
    pub fn points(&self) -> Vec<SweepSetting> {
        let mut out = Vec::new();
        for &horizon in &self.horizon {
            for &inv_eta in &self.inv_eta {
                for &beta_pess in &self.beta_pess {
                    for &sigma in &self.sigma {
                        for &smoothing in &self.smoothing {
                            for &pessimism in &self.pessimism {
                                out.push(SweepSetting {
                                    horizon,
                                    inv_eta,
                                    beta_pess,
                                    sigma,
                                    smoothing,
                                    pessimism,
                                });
                            }
                        }
                    }
                }
            }
        }
        out
    }

    fn check(&self) -> Result<()> {
        let bad = |m: &str| Err(Error::Input(format!("offline sweep: {m}")));
        if self.horizon.is_empty()
            || self.inv_eta.is_empty()
            || self.beta_pess.is_empty()
            || self.sigma.is_empty()
            || self.smoothing.is_empty()
            || self.pessimism.is_empty()
        {
            return bad("every grid axis needs at least one value");
        }
        if self.horizon.contains(&0) {
            return bad("horizons must be at least 1");
        }
        if self.inv_eta.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return bad("1/η values must be positive");
        }
        if self
            .beta_pess
            .iter()
            .chain(&self.sigma)
            .any(|v| !(v.is_finite() && *v >= 0.0))
        {
            return bad("β_pess and σ values must be non-negative");
        }
        if self.smoothing.iter().any(|v| !(0.0..1.0).contains(v)) {
            return bad("smoothing values must lie in [0, 1)");
        }
        Ok(())
    }
}

/// One point of the grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweepSetting {
    pub horizon: usize,
    pub inv_eta: f64,
    pub beta_pess: f64,
    pub sigma: f64,
    pub smoothing: f64,
    pub pessimism: Pessimism,
}

impl SweepSetting {
    /// The planner section with this setting (β = 1 and one iteration, as ARC-offline has).
    pub fn apply(&self, config: &Config) -> crate::config::PlannerConfig {
        let mut p = config.planner.clone();
        p.actor_fraction = 1.0;
        p.iterations = 1;
        p.horizon = self.horizon;
        p.temperature = 1.0 / self.inv_eta;
        p.beta_pess = self.beta_pess;
        p.actor_noise_std = self.sigma;
        p.action_smoothing = self.smoothing;
        p.pessimism = self.pessimism;
        p
    }

    /// The `--set` flags that select it.
    pub fn flags(&self) -> String {
        format!(
            "--set planner.horizon={} --set planner.temperature={} --set planner.beta_pess={} --set planner.actor_noise_std={} --set planner.action_smoothing={} --set planner.pessimism={}",
            self.horizon,
            1.0 / self.inv_eta,
            self.beta_pess,
            self.sigma,
            self.smoothing,
            self.pessimism.as_str()
        )
    }

    /// The first four CSV columns.
    fn key(&self) -> String {
        format!(
            "{},{},{},{}",
            self.horizon, self.inv_eta, self.beta_pess, self.sigma
        )
    }

    /// What identifies a point among the rows already done.
    fn done_key(&self) -> String {
        format!(
            "{},{},{}",
            self.key(),
            self.smoothing,
            self.pessimism.as_str()
        )
    }
}

/// What one point scored on the validation episodes.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRow {
    pub setting: SweepSetting,
    pub episodes: usize,
    pub mean_return: f64,
    pub std_return: f64,
    pub score: Option<f64>,
    pub plan_ms: f64,
}

/// The sweep's outcome.
#[derive(Debug, Clone)]
pub struct SweepSummary {
    pub rows: Vec<SweepRow>,
    /// The base learner on the validation episodes.
    pub base_return: f64,
    /// The best point and the base learner on the run's evaluation episodes (when finished).
    pub best_held_out: Option<(SweepSetting, f64, f64)>,
    pub interrupted: bool,
    pub csv: PathBuf,
    pub markdown: Option<PathBuf>,
}

/// `smoothing` and `pessimism` are last so that a `sweep.csv` written before they existed (its
/// rows: smoothing 0, member-variance) still reads; such a file is rewritten with this header
/// before new rows are appended.
const HEADER: &str = "horizon,inv_eta,beta_pess,sigma,episodes,return_mean,return_std,score,plan_ms,smoothing,pessimism";

fn read_rows(path: &Path) -> Result<Vec<SweepRow>> {
    if !path.exists() {
        return Ok(Vec::new());
    }
    let text = std::fs::read_to_string(path).at(path)?;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let parse = |k: usize| -> Result<f64> {
            f.get(k).and_then(|v| v.parse::<f64>().ok()).ok_or_else(|| {
                Error::Input(format!(
                    "{} line {}: not a sweep row; move the file away to start afresh",
                    path.display(),
                    i + 1
                ))
            })
        };
        rows.push(SweepRow {
            setting: SweepSetting {
                horizon: parse(0)? as usize,
                inv_eta: parse(1)?,
                beta_pess: parse(2)?,
                sigma: parse(3)?,
                smoothing: if f.len() > 9 { parse(9)? } else { 0.0 },
                pessimism: match f.get(10) {
                    None => Pessimism::MemberVariance,
                    Some(v) => v.parse().map_err(|e| {
                        Error::Input(format!("{} line {}: {e}", path.display(), i + 1))
                    })?,
                },
            },
            episodes: parse(4)? as usize,
            mean_return: parse(5)?,
            std_return: parse(6)?,
            score: f.get(7).and_then(|v| v.parse().ok()),
            plan_ms: parse(8)?,
        });
    }
    Ok(rows)
}

/// One `sweep.csv` line (with its newline) in [`HEADER`]'s columns.
fn csv_line(row: &SweepRow) -> String {
    format!(
        "{},{},{:.4},{:.4},{},{:.3},{},{}\n",
        row.setting.key(),
        row.episodes,
        row.mean_return,
        row.std_return,
        row.score.map(|s| format!("{s:.4}")).unwrap_or_default(),
        row.plan_ms,
        row.setting.smoothing,
        row.setting.pessimism.as_str()
    )
}

/// Runs the sweep of `grid` on the latest checkpoint of `run`, `episodes` validation episodes per
/// point, writing into `out` (default `<run>/sweep`).
pub fn offline_sweep(
    run: &Path,
    grid: &SweepGrid,
    episodes: usize,
    out: Option<&Path>,
    stop: &AtomicBool,
) -> Result<SweepSummary> {
    grid.check()?;
    if episodes == 0 {
        return Err(Error::Input(
            "offline sweep: --episodes must be at least 1".into(),
        ));
    }
    let (run_dir, config) = RunDir::open(run)?;
    if !config.run.algo.is_offline_loop() {
        return Err(Error::Input(format!(
            "{} is a `{}` run; the sweep plans with a LOOP offline run (train --algo loop-crr or loop-plas)",
            run.display(),
            config.run.algo
        )));
    }
    // The run's own checkpoint (another run's is refused).
    let Some((ckpt, state)) = run_dir.latest_checkpoint()? else {
        return Err(Error::Input(format!(
            "{} has no checkpoint yet: finish it with `loop-rl train --resume {}` first",
            run.display(),
            run.display()
        )));
    };
    let mut env = build_env(&config)?;
    let mut agent: LoopOfflineAgent = build_loop_offline(&config, env.as_ref())?;
    agent.load(&ckpt, true)?;
    let (_, refs): (_, Option<ReferenceScores>) = load_dataset(&config)?;
    let seeds = Seeds::new(config.run.seed);
    let val_seed = seeds.seed("sweep");
    let out = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| run.join("sweep"));
    std::fs::create_dir_all(&out).at(&out)?;
    let csv = out.join("sweep.csv");
    let mut rows = read_rows(&csv)?;
    let old_header = std::fs::read_to_string(&csv)
        .ok()
        .and_then(|t| t.lines().next().map(|h| h != HEADER));
    if old_header == Some(true) {
        // A file from before the smoothing column: the same rows under the current header.
        let mut text = format!("{HEADER}\n");
        for r in &rows {
            text.push_str(&csv_line(r));
        }
        let tmp = out.join("sweep.csv.tmp");
        std::fs::write(&tmp, text).at(&tmp)?;
        std::fs::rename(&tmp, &csv).at(&csv)?;
    }
    let new_file = !csv.exists();
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&csv)
        .at(&csv)?;
    if new_file {
        writeln!(file, "{HEADER}").at(&csv)?;
    }
    let score = |r: f64| refs.as_ref().map(|s| normalised_score(r, s));
    let base = evaluate(env.as_mut(), episodes, val_seed, |o, new, a| {
        agent.act_eval_extra(0, o, new, a)
    })?;
    let points = grid.points();
    println!(
        "sweep of {} ARC-offline settings on {} ({} at gradient step {}), {episodes} validation episodes each; base learner {:.1}{}",
        points.len(),
        run.display(),
        config.run.algo,
        state.step,
        base.mean_return(),
        score(base.mean_return())
            .map(|s| format!(" (score {s:.1})"))
            .unwrap_or_default()
    );
    let done: std::collections::HashSet<String> =
        rows.iter().map(|r| r.setting.done_key()).collect();
    let mut interrupted = false;
    for (i, p) in points.iter().enumerate() {
        if done.contains(&p.done_key()) {
            continue;
        }
        if stop.load(Ordering::SeqCst) {
            interrupted = true;
            break;
        }
        agent.set_planner(&p.apply(&config))?;
        let r = evaluate(env.as_mut(), episodes, val_seed, |o, new, a| {
            agent.act_eval(o, new, a)
        })?;
        agent.end_evaluation();
        let plan_ms = agent.take_metrics().get("plan_ms").unwrap_or(f64::NAN);
        let row = SweepRow {
            setting: *p,
            episodes,
            mean_return: r.mean_return(),
            std_return: r.std_return(),
            score: score(r.mean_return()),
            plan_ms,
        };
        write!(file, "{}", csv_line(&row)).at(&csv)?;
        file.flush().at(&csv)?;
        println!(
            "[{}/{}] h {} 1/η {} β_pess {} σ {} smoothing {} {}: {:.1} ± {:.1}",
            i + 1,
            points.len(),
            p.horizon,
            p.inv_eta,
            p.beta_pess,
            p.sigma,
            p.smoothing,
            p.pessimism.as_str(),
            row.mean_return,
            row.std_return
        );
        rows.push(row);
    }
    let mut summary = SweepSummary {
        rows,
        base_return: base.mean_return(),
        best_held_out: None,
        interrupted,
        csv,
        markdown: None,
    };
    if interrupted || summary.rows.is_empty() {
        return Ok(summary);
    }
    let best = summary
        .rows
        .iter()
        .filter(|r| points.contains(&r.setting))
        .max_by(|a, b| a.mean_return.total_cmp(&b.mean_return))
        .map(|r| r.setting)
        .expect("a finished sweep has rows");
    // The best point on the run's own evaluation episodes, which chose nothing.
    let eval_seed = seeds.seed("eval");
    agent.set_planner(&best.apply(&config))?;
    let held = evaluate(
        env.as_mut(),
        config.run.eval_episodes,
        eval_seed,
        |o, new, a| agent.act_eval(o, new, a),
    )?;
    let held_base = evaluate(
        env.as_mut(),
        config.run.eval_episodes,
        eval_seed,
        |o, new, a| agent.act_eval_extra(0, o, new, a),
    )?;
    summary.best_held_out = Some((best, held.mean_return(), held_base.mean_return()));
    let md = out.join("sweep.md");
    std::fs::write(&md, markdown(&summary, &config, refs.as_ref(), &points)).at(&md)?;
    summary.markdown = Some(md);
    Ok(summary)
}

fn markdown(
    s: &SweepSummary,
    config: &Config,
    refs: Option<&ReferenceScores>,
    points: &[SweepSetting],
) -> String {
    let score = |r: f64| {
        refs.map(|x| format!("{:.1}", normalised_score(r, x)))
            .unwrap_or_else(|| "–".into())
    };
    let mut t = String::new();
    let _ = writeln!(
        t,
        "# ARC-offline sweep: {} on {} ({})\n",
        config.run.algo, config.env.id, config.offline.dataset
    );
    if let Some((best, loop_r, base_r)) = s.best_held_out {
        let _ = writeln!(
            t,
            "Best setting h {}, 1/η {}, β_pess {} ({}), σ {}, smoothing {} (`{}`). On the run's {} evaluation episodes: LOOP {:.1} (score {}), base {:.1} (score {}).\n",
            best.horizon,
            best.inv_eta,
            best.beta_pess,
            best.pessimism.as_str(),
            best.sigma,
            best.smoothing,
            best.flags(),
            config.run.eval_episodes,
            loop_r,
            score(loop_r),
            base_r,
            score(base_r)
        );
    }
    let _ = writeln!(
        t,
        "Validation episodes: base learner {:.1} (score {}).\n",
        s.base_return,
        score(s.base_return)
    );
    t.push_str(
        "| h | 1/η | β_pess | σ | smoothing | pessimism | return | score | plan ms |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut rows: Vec<&SweepRow> = s
        .rows
        .iter()
        .filter(|r| points.contains(&r.setting))
        .collect();
    rows.sort_by(|a, b| b.mean_return.total_cmp(&a.mean_return));
    for r in rows {
        let _ = writeln!(
            t,
            "| {} | {} | {} | {} | {} | {} | {:.1} ± {:.1} | {} | {:.1} |",
            r.setting.horizon,
            r.setting.inv_eta,
            r.setting.beta_pess,
            r.setting.sigma,
            r.setting.smoothing,
            r.setting.pessimism.as_str(),
            r.mean_return,
            r.std_return,
            r.score
                .map(|x| format!("{x:.1}"))
                .unwrap_or_else(|| "–".into()),
            r.plan_ms
        );
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{ConfigBuilder, table4_presets};

    /// A `sweep.csv` from before the smoothing and pessimism columns reads with their old values
    /// (0, member-variance); rows written now read back as written.
    #[test]
    fn sweep_rows_read_back_old_and_new() {
        let dir = tempfile::tempdir().unwrap();
        let old = dir.path().join("old.csv");
        std::fs::write(
            &old,
            "horizon,inv_eta,beta_pess,sigma,episodes,return_mean,return_std,score,plan_ms\n\
             2,1,0.5,0.01,2,-150.0000,3.0000,,1.500\n",
        )
        .unwrap();
        let rows = read_rows(&old).unwrap();
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].setting.smoothing, 0.0);
        assert_eq!(rows[0].setting.pessimism, Pessimism::MemberVariance);
        let mut row = rows[0].clone();
        row.setting.smoothing = 0.2;
        row.setting.pessimism = Pessimism::ParticleStd;
        let new = dir.path().join("new.csv");
        std::fs::write(&new, format!("{HEADER}\n{}", csv_line(&row))).unwrap();
        let back = read_rows(&new).unwrap();
        assert_eq!(back[0].setting, row.setting);
        assert_ne!(back[0].setting.done_key(), rows[0].setting.done_key());
        let grid = SweepGrid {
            pessimism: vec![Pessimism::MemberVariance, Pessimism::ParticleStd],
            ..SweepGrid::default()
        };
        assert_eq!(grid.points().len(), 2 * SweepGrid::default().points().len());
    }

    /// Issue 20 item 9: every Table 4 setting (and the generic `arc-offline`) is a point of the
    /// default grid, which appendix C.3's σ ∈ {0.01, 0.05, 0.1} was not (Table 4 has σ 0.4).
    #[test]
    fn the_default_grid_covers_table_4() {
        let points = SweepGrid::default().points();
        assert_eq!(points.len(), 3 * 6 * 4 * 6);
        for (name, _, toml) in table4_presets() {
            let c = ConfigBuilder::new()
                .toml_str(&toml)
                .unwrap()
                .build()
                .unwrap();
            let p = &c.planner;
            let hit = points.iter().any(|s| {
                let planned = s.apply(&c);
                planned.horizon == p.horizon
                    && (planned.temperature - p.temperature).abs() <= 1e-12 * p.temperature
                    && planned.beta_pess == p.beta_pess
                    && planned.actor_noise_std == p.actor_noise_std
                    && planned.action_smoothing == 0.0
            });
            assert!(hit, "{name}: {p:?} is not in the default grid");
        }
    }
}
