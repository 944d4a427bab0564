//! The range of every float key and the sane upper bound of every size key, checked in one pass
//! over the serialised config so that no key is left out.

use super::{Config, ConfigError};

/// The stated range of every float key: `(key, low, high, low_open)`, i.e. low ≤ v ≤ high (or
/// low < v when `low_open`). [`Config::validate`] checks every float of the config against this
/// table, and rejects NaN and ±∞ everywhere, naming the key; a float key missing from the table
/// is a test failure (`every_float_key_has_a_bound`).
pub const FLOAT_BOUNDS: &[(&str, f64, f64, bool)] = &[
    ("run.log_every_s", 0.0, 1e6, true),
    ("sac.actor_lr", 0.0, 1.0, true),
    ("sac.critic_lr", 0.0, 1.0, true),
    ("sac.alpha_lr", 0.0, 1.0, true),
    ("sac.gamma", 0.0, 1.0, false),
    ("sac.tau", 0.0, 1.0, false),
    // α = exp(init_log_alpha) in [2e-9, 148]: beyond it the soft targets overflow.
    ("sac.init_log_alpha", -20.0, 5.0, false),
    ("sac.target_entropy_scale", -10.0, 10.0, false),
    ("sac.updates_per_step", 0.0, 1000.0, true),
    ("plas.vae_lr", 0.0, 1.0, true),
    ("plas.kl_weight", 0.0, 1e6, false),
    ("plas.actor_lr", 0.0, 1.0, true),
    ("plas.critic_lr", 0.0, 1.0, true),
    ("plas.gamma", 0.0, 1.0, false),
    ("plas.tau", 0.0, 1.0, false),
    ("plas.lambda", 0.0, 1.0, false),
    ("plas.max_latent_action", 0.0, 100.0, true),
    ("plas.perturbation", 0.0, 10.0, false),
    ("crr.actor_lr", 0.0, 1.0, true),
    ("crr.critic_lr", 0.0, 1.0, true),
    ("crr.gamma", 0.0, 1.0, false),
    ("crr.tau", 0.0, 1.0, false),
    ("crr.beta", 0.0, 1e6, true),
    ("crr.max_weight", 0.0, 1e6, true),
    ("crr.updates_per_step", 0.0, 1e4, false),
    ("model.lr", 0.0, 1.0, true),
    ("model.weight_decay", 0.0, 1.0, false),
    ("model.logvar_min", -100.0, 100.0, false),
    ("model.logvar_max", -100.0, 100.0, false),
    ("model.holdout_ratio", 0.0, 0.9, false),
    ("model.improvement", 0.0, 1.0, false),
    ("planner.actor_fraction", 0.0, 1.0, false),
    ("planner.temperature", 0.0, 1e6, true),
    ("planner.momentum", 0.0, 1.0, false),
    ("planner.mean_momentum", 0.0, 1.0, false),
    ("planner.beta_pess", 0.0, 1e6, false),
    ("planner.actor_noise_std", 0.0, 100.0, false),
    // β = 1 would ignore the new plan entirely; [0, 1) is checked by `validate` too.
    ("planner.action_smoothing", 0.0, 1.0, false),
    ("safe.cost_threshold", 0.0, 1e6, false),
    ("safe.cost_scale", 0.0, 1e6, false),
    ("ppo_lag.actor_lr", 0.0, 1.0, true),
    ("ppo_lag.critic_lr", 0.0, 1.0, true),
    ("ppo_lag.clip", 0.0, 1.0, true),
    ("ppo_lag.target_kl", 0.0, 1e3, false),
    ("ppo_lag.max_grad_norm", 0.0, 1e6, true),
    ("ppo_lag.critic_l2", 0.0, 1e3, false),
    ("ppo_lag.gamma", 0.0, 1.0, false),
    ("ppo_lag.gae_lambda", 0.0, 1.0, false),
    ("ppo_lag.cost_gamma", 0.0, 1.0, false),
    ("ppo_lag.cost_gae_lambda", 0.0, 1.0, false),
    ("ppo_lag.init_log_std", -20.0, 5.0, false),
    ("ppo_lag.entropy_coef", 0.0, 1e3, false),
    ("ppo_lag.cost_limit", 0.0, 1e9, false),
    ("ppo_lag.lambda_init", 0.0, 1e6, false),
    ("ppo_lag.lambda_lr", 0.0, 1.0, true),
    ("cpo.init_log_std", -20.0, 5.0, false),
    ("cpo.target_kl", 0.0, 10.0, true),
    ("cpo.damping", 0.0, 1e3, false),
    ("cpo.backtrack_coeff", 0.0, 1.0, true),
    ("cpo.critic_lr", 0.0, 1.0, true),
    ("cpo.gamma", 0.0, 1.0, false),
    ("cpo.gae_lambda", 0.0, 1.0, false),
    ("cpo.cost_gamma", 0.0, 1.0, false),
    ("cpo.cost_gae_lambda", 0.0, 1.0, false),
    ("cpo.cost_limit", 0.0, 1e9, false),
    ("lbpo.action_noise", 0.0, 100.0, true),
    ("lbpo.gamma", 0.0, 1.0, true),
    ("lbpo.beta", 0.0, 1e6, true),
    ("lbpo.beta_threshold", 0.0, 1e9, false),
    ("lbpo.max_kl", 0.0, 1e3, true),
    ("lbpo.damping", 0.0, 1e3, false),
    ("lbpo.accept_ratio", 0.0, 1.0, false),
    ("lbpo.critic_lr", 0.0, 1.0, true),
    ("lbpo.cost_limit", 0.0, 1e9, false),
    ("mbpo.real_ratio", 0.0, 1.0, false),
    ("polo.value_lr", 0.0, 1.0, true),
    // 0 would freeze the copy at V's initial weights.
    ("polo.target_tau", 0.0, 1.0, true),
    ("mopo.penalty", 0.0, 1e6, false),
    ("mopo.real_ratio", 0.0, 1.0, false),
];

/// Upper bounds of the sizes that decide an allocation (`(key, max)`; for a list of layer widths,
/// each width), checked before anything is allocated. They are far above any published setting
/// and keep a typo (`sac.batch_size = 2560000000`) from aborting the process.
pub const SIZE_BOUNDS: &[(&str, u64)] = &[
    ("run.threads", 1024),
    ("run.eval_episodes", 1_000_000),
    ("env.action_repeat", 1000),
    ("sac.batch_size", MAX_BATCH),
    ("sac.buffer_size", 100_000_000),
    ("sac.actor_hidden", MAX_WIDTH),
    ("sac.critic_hidden", MAX_WIDTH),
    ("crr.batch_size", MAX_BATCH),
    ("crr.action_samples", 1024),
    ("crr.actor_hidden", MAX_WIDTH),
    ("crr.critic_hidden", MAX_WIDTH),
    ("crr.start_steps", 100_000_000),
    ("crr.buffer_size", 100_000_000),
    ("plas.batch_size", MAX_BATCH),
    ("plas.latent_factor", 64),
    ("plas.vae_hidden", MAX_WIDTH),
    ("plas.actor_hidden", MAX_WIDTH),
    ("plas.critic_hidden", MAX_WIDTH),
    ("plas.perturbation_hidden", MAX_WIDTH),
    ("model.ensemble_size", 64),
    ("model.elites", 64),
    ("model.hidden", MAX_WIDTH),
    ("model.batch_size", MAX_BATCH),
    ("model.max_holdout", 10_000_000),
    ("planner.horizon", 1000),
    ("planner.population", 100_000),
    ("planner.particles", 1024),
    ("planner.iterations", 1000),
    ("planner.cem_elites", 100_000),
    ("safe.min_safe", 100_000),
    ("ppo_lag.hidden", MAX_WIDTH),
    ("ppo_lag.steps_per_epoch", 10_000_000),
    ("ppo_lag.update_iters", 10_000),
    ("ppo_lag.batch_size", MAX_BATCH),
    ("cpo.hidden", MAX_WIDTH),
    ("cpo.steps_per_epoch", 10_000_000),
    ("cpo.cg_iters", 10_000),
    ("cpo.backtrack_iters", 1000),
    ("cpo.critic_iters", 10_000),
    ("cpo.critic_batch_size", 10_000_000),
    ("lbpo.actor_hidden", MAX_WIDTH),
    ("lbpo.critic_hidden", MAX_WIDTH),
    ("lbpo.steps_per_epoch", 10_000_000),
    ("lbpo.cg_iters", 10_000),
    ("lbpo.backtrack_iters", 1000),
    ("lbpo.mix_steps", 1000),
    ("lbpo.critic_iters", 10_000),
    ("lbpo.critic_batch_size", 10_000_000),
    ("sac_ve.horizon", 1000),
    ("mbpo.rollout_batch_size", 10_000_000),
    ("mbpo.rollout_schedule", 100_000_000),
    ("mbpo.epoch_length", 100_000_000),
    ("mbpo.retain_epochs", 1000),
    ("mbpo.updates_per_step", 1000),
    ("mbpo.start_steps", 100_000_000),
    ("polo.value_batch", MAX_BATCH),
    ("polo.update_every", 100_000_000),
    ("polo.value_updates", 10_000),
    ("polo.value_hidden", MAX_WIDTH),
    ("mopo.rollout_length", 1000),
    ("mopo.rollout_batch_size", 10_000_000),
    ("mopo.rollout_every", 100_000_000),
    ("mopo.retain_epochs", 1000),
];

/// The widest hidden layer a config may ask for (the paper's widest is 750).
pub const MAX_WIDTH: u64 = 8192;
/// The largest minibatch a config may ask for (the paper's largest is 256).
pub const MAX_BATCH: u64 = 65_536;
/// Hidden layers per network at most.
pub const MAX_LAYERS: usize = 64;
/// Rows of one planner call through the model at most: (N + ⌊β·N⌋) candidates × P particles ×
/// elites (the paper's: 105 × 4 × 5 = 2100).
pub const MAX_PLAN_ROWS: u64 = 1 << 22;

impl Config {
    /// Every float finite and within [`FLOAT_BOUNDS`], every size within [`SIZE_BOUNDS`]: one
    /// pass over the serialised config, so that no key is left out.
    pub(super) fn check_bounds(&self) -> Result<(), ConfigError> {
        let bad = |msg: String| Err(ConfigError::Invalid(msg));
        let table = toml::Table::try_from(self).expect("the config serialises");
        for (section, keys) in &table {
            let Some(keys) = keys.as_table() else {
                continue;
            };
            for (key, value) in keys {
                let path = format!("{section}.{key}");
                let items: Vec<&toml::Value> = match value {
                    toml::Value::Array(items) => items.iter().collect(),
                    v => vec![v],
                };
                if let toml::Value::Array(items) = value
                    && items.len() > MAX_LAYERS
                {
                    return bad(format!(
                        "{path} has {} entries; at most {MAX_LAYERS} are allowed",
                        items.len()
                    ));
                }
                for item in items {
                    match item {
                        toml::Value::Float(v) => {
                            if !v.is_finite() {
                                return bad(format!("{path} = {v} is not a finite number"));
                            }
                            if let Some(&(_, lo, hi, open)) =
                                FLOAT_BOUNDS.iter().find(|(k, ..)| *k == path)
                            {
                                let low_ok = if open { *v > lo } else { *v >= lo };
                                if !(low_ok && *v <= hi) {
                                    let l = if open { "(" } else { "[" };
                                    return bad(format!(
                                        "{path} = {v} is out of range: it must lie in {l}{lo}, {hi}]"
                                    ));
                                }
                            }
                        }
                        toml::Value::Integer(v) => {
                            if let Some(&(_, max)) = SIZE_BOUNDS.iter().find(|(k, _)| *k == path)
                                && u64::try_from(*v).is_ok_and(|v| v > max)
                            {
                                return bad(format!(
                                    "{path} = {v} is larger than the sane bound {max}; lower it"
                                ));
                            }
                        }
                        _ => {}
                    }
                }
            }
        }
        let p = &self.planner;
        let actors = (p.actor_fraction * p.population as f64).floor() as u64;
        let rows = (p.population as u64 + actors)
            .saturating_mul(p.particles as u64)
            .saturating_mul(self.model.elites as u64);
        if rows > MAX_PLAN_ROWS {
            return bad(format!(
                "the planner would roll {rows} rows through the model per call (planner.population {} plus actor candidates, × planner.particles {} × model.elites {}); at most {MAX_PLAN_ROWS} are allowed",
                p.population, p.particles, self.model.elites
            ));
        }
        Ok(())
    }
}
