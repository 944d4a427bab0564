//! Range checks that the types alone do not express: each section checks its own keys, and
//! [`Config::validate`] adds the rules that join sections (the algorithm and its dataset, the
//! planner and the model).

use super::*;

/// The checks one key gets, each failing with a message that names the key.
fn at_least_one(key: &str, v: usize) -> Result<(), ConfigError> {
    if v == 0 {
        return Err(ConfigError::Invalid(format!("{key} must be at least 1")));
    }
    Ok(())
}

fn positive(key: &str, v: f64) -> Result<(), ConfigError> {
    if !(v.is_finite() && v > 0.0) {
        return Err(ConfigError::Invalid(format!(
            "{key} = {v} must be a positive number"
        )));
    }
    Ok(())
}

fn non_negative(key: &str, v: f64) -> Result<(), ConfigError> {
    if !(v.is_finite() && v >= 0.0) {
        return Err(ConfigError::Invalid(format!(
            "{key} = {v} must be a non-negative number"
        )));
    }
    Ok(())
}

fn within(key: &str, v: f64, lo: f64, hi: f64) -> Result<(), ConfigError> {
    if !(lo..=hi).contains(&v) {
        return Err(ConfigError::Invalid(format!(
            "{key} = {v} must lie in [{lo}, {hi}]"
        )));
    }
    Ok(())
}

fn widths(lists: &[&[usize]]) -> Result<(), ConfigError> {
    if lists.iter().any(|h| h.contains(&0)) {
        return Err(ConfigError::Invalid(
            "hidden layer widths must be at least 1".into(),
        ));
    }
    Ok(())
}

impl RunConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (key, v) in [
            ("run.steps", self.steps),
            ("run.eval_every", self.eval_every),
            ("run.eval_episodes", self.eval_episodes),
            ("run.checkpoint_every", self.checkpoint_every),
            ("run.threads", self.threads),
        ] {
            at_least_one(key, v)?;
        }
        if !(self.log_every_s.is_finite() && self.log_every_s > 0.0) {
            return Err(ConfigError::Invalid(
                "run.log_every_s must be a positive number of seconds".into(),
            ));
        }
        Ok(())
    }
}

impl EnvConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        at_least_one("env.action_repeat", self.action_repeat)
    }
}

impl SacConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        at_least_one("sac.batch_size", self.batch_size)?;
        at_least_one("sac.buffer_size", self.buffer_size)?;
        within("sac.gamma", self.gamma, 0.0, 1.0)?;
        within("sac.tau", self.tau, 0.0, 1.0)?;
        for (key, v) in [
            ("sac.actor_lr", self.actor_lr),
            ("sac.critic_lr", self.critic_lr),
            ("sac.alpha_lr", self.alpha_lr),
            ("sac.updates_per_step", self.updates_per_step),
        ] {
            positive(key, v)?;
        }
        widths(&[&self.actor_hidden, &self.critic_hidden])
    }
}

impl CrrConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        at_least_one("crr.batch_size", self.batch_size)?;
        at_least_one("crr.action_samples", self.action_samples)?;
        at_least_one("crr.buffer_size", self.buffer_size)?;
        if !(self.beta > 0.0 && self.max_weight > 0.0) {
            return Err(ConfigError::Invalid(
                "crr.beta and crr.max_weight must be positive".into(),
            ));
        }
        positive("crr.actor_lr", self.actor_lr)?;
        positive("crr.critic_lr", self.critic_lr)?;
        within("crr.gamma", self.gamma, 0.0, 1.0)?;
        within("crr.tau", self.tau, 0.0, 1.0)?;
        widths(&[&self.actor_hidden, &self.critic_hidden])
    }
}

impl PlasConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        at_least_one("plas.batch_size", self.batch_size)?;
        at_least_one("plas.latent_factor", self.latent_factor)?;
        for (key, v) in [
            ("plas.vae_lr", self.vae_lr),
            ("plas.actor_lr", self.actor_lr),
            ("plas.critic_lr", self.critic_lr),
            ("plas.max_latent_action", self.max_latent_action),
        ] {
            positive(key, v)?;
        }
        non_negative("plas.kl_weight", self.kl_weight)?;
        non_negative("plas.perturbation", self.perturbation)?;
        for (key, v) in [
            ("plas.gamma", self.gamma),
            ("plas.tau", self.tau),
            ("plas.lambda", self.lambda),
        ] {
            within(key, v, 0.0, 1.0)?;
        }
        widths(&[
            &self.vae_hidden,
            &self.actor_hidden,
            &self.critic_hidden,
            &self.perturbation_hidden,
        ])
    }
}

impl ModelConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (key, v) in [
            ("model.ensemble_size", self.ensemble_size),
            ("model.elites", self.elites),
            ("model.batch_size", self.batch_size),
            ("model.train_every", self.train_every),
        ] {
            at_least_one(key, v)?;
        }
        if self.elites > self.ensemble_size {
            return Err(ConfigError::Invalid(format!(
                "model.elites ({}) cannot exceed model.ensemble_size ({})",
                self.elites, self.ensemble_size
            )));
        }
        if self.weight_decay.len() != self.hidden.len() + 1 {
            return Err(ConfigError::Invalid(format!(
                "model.weight_decay needs one value per layer: {} hidden layers + the output = {}, got {}",
                self.hidden.len(),
                self.hidden.len() + 1,
                self.weight_decay.len()
            )));
        }
        if self.logvar_min >= self.logvar_max {
            return Err(ConfigError::Invalid(
                "model.logvar_min must be below model.logvar_max".into(),
            ));
        }
        within("model.holdout_ratio", self.holdout_ratio, 0.0, 0.9)?;
        positive("model.lr", self.lr)?;
        widths(&[&self.hidden])
    }
}

impl PlannerConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (key, v) in [
            ("planner.population", self.population),
            ("planner.particles", self.particles),
            ("planner.iterations", self.iterations),
            ("planner.cem_elites", self.cem_elites),
        ] {
            at_least_one(key, v)?;
        }
        within("planner.actor_fraction", self.actor_fraction, 0.0, 1.0)?;
        within("planner.momentum", self.momentum, 0.0, 1.0)?;
        within("planner.mean_momentum", self.mean_momentum, 0.0, 1.0)?;
        if !(0.0..1.0).contains(&self.action_smoothing) {
            return Err(ConfigError::Invalid(format!(
                "planner.action_smoothing = {} must lie in [0, 1) (1 would ignore the new plan)",
                self.action_smoothing
            )));
        }
        positive("planner.temperature", self.temperature)?;
        non_negative("planner.beta_pess", self.beta_pess)?;
        non_negative("planner.actor_noise_std", self.actor_noise_std)
    }
}

impl SafeConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        non_negative("safe.cost_scale", self.cost_scale)
    }
}

impl PpoLagConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        at_least_one("ppo_lag.steps_per_epoch", self.steps_per_epoch)?;
        at_least_one("ppo_lag.update_iters", self.update_iters)?;
        at_least_one("ppo_lag.batch_size", self.batch_size)?;
        for (key, v) in [
            ("ppo_lag.actor_lr", self.actor_lr),
            ("ppo_lag.critic_lr", self.critic_lr),
            ("ppo_lag.clip", self.clip),
            ("ppo_lag.max_grad_norm", self.max_grad_norm),
            ("ppo_lag.lambda_lr", self.lambda_lr),
        ] {
            positive(key, v)?;
        }
        for (key, v) in [
            ("ppo_lag.target_kl", self.target_kl),
            ("ppo_lag.critic_l2", self.critic_l2),
            ("ppo_lag.entropy_coef", self.entropy_coef),
            ("ppo_lag.cost_limit", self.cost_limit),
            ("ppo_lag.lambda_init", self.lambda_init),
        ] {
            non_negative(key, v)?;
        }
        for (key, v) in [
            ("ppo_lag.gamma", self.gamma),
            ("ppo_lag.gae_lambda", self.gae_lambda),
            ("ppo_lag.cost_gamma", self.cost_gamma),
            ("ppo_lag.cost_gae_lambda", self.cost_gae_lambda),
        ] {
            within(key, v, 0.0, 1.0)?;
        }
        if !self.init_log_std.is_finite() {
            return Err(ConfigError::Invalid(
                "ppo_lag.init_log_std must be a finite number".into(),
            ));
        }
        widths(&[&self.hidden])
    }
}

impl CpoConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        at_least_one("cpo.steps_per_epoch", self.steps_per_epoch)?;
        at_least_one("cpo.cg_iters", self.cg_iters)?;
        at_least_one("cpo.backtrack_iters", self.backtrack_iters)?;
        at_least_one("cpo.critic_batch_size", self.critic_batch_size)?;
        for (key, v) in [
            ("cpo.target_kl", self.target_kl),
            ("cpo.critic_lr", self.critic_lr),
        ] {
            positive(key, v)?;
        }
        for (key, v) in [
            ("cpo.damping", self.damping),
            ("cpo.cost_limit", self.cost_limit),
        ] {
            non_negative(key, v)?;
        }
        for (key, v) in [
            ("cpo.gamma", self.gamma),
            ("cpo.gae_lambda", self.gae_lambda),
            ("cpo.cost_gamma", self.cost_gamma),
            ("cpo.cost_gae_lambda", self.cost_gae_lambda),
        ] {
            within(key, v, 0.0, 1.0)?;
        }
        if !(self.backtrack_coeff > 0.0 && self.backtrack_coeff < 1.0) {
            return Err(ConfigError::Invalid(format!(
                "cpo.backtrack_coeff = {} must lie in (0, 1): each line-search step shrinks the step by it",
                self.backtrack_coeff
            )));
        }
        widths(&[&self.hidden])
    }
}

impl LbpoConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        at_least_one("lbpo.steps_per_epoch", self.steps_per_epoch)?;
        at_least_one("lbpo.cg_iters", self.cg_iters)?;
        at_least_one("lbpo.backtrack_iters", self.backtrack_iters)?;
        at_least_one("lbpo.mix_steps", self.mix_steps)?;
        at_least_one("lbpo.critic_batch_size", self.critic_batch_size)?;
        for (key, v) in [
            ("lbpo.action_noise", self.action_noise),
            ("lbpo.beta", self.beta),
            ("lbpo.max_kl", self.max_kl),
            ("lbpo.critic_lr", self.critic_lr),
        ] {
            positive(key, v)?;
        }
        for (key, v) in [
            ("lbpo.beta_threshold", self.beta_threshold),
            ("lbpo.damping", self.damping),
            ("lbpo.accept_ratio", self.accept_ratio),
            ("lbpo.cost_limit", self.cost_limit),
        ] {
            non_negative(key, v)?;
        }
        if !(self.gamma > 0.0 && self.gamma < 1.0) {
            return Err(ConfigError::Invalid(format!(
                "lbpo.gamma = {} must lie in (0, 1): the barrier's room is (1 − γ)(d − J_c)",
                self.gamma
            )));
        }
        widths(&[&self.actor_hidden, &self.critic_hidden])
    }
}

impl MbpoConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        at_least_one("mbpo.rollout_batch_size", self.rollout_batch_size)?;
        at_least_one("mbpo.epoch_length", self.epoch_length)?;
        at_least_one("mbpo.retain_epochs", self.retain_epochs)?;
        at_least_one("mbpo.updates_per_step", self.updates_per_step)?;
        let s = &self.rollout_schedule;
        if s.len() != 4 {
            return Err(ConfigError::Invalid(format!(
                "mbpo.rollout_schedule = {s:?} must have 4 entries: [min_epoch, max_epoch, min_length, max_length], e.g. [20, 150, 1, 15]"
            )));
        }
        if s[0] >= s[1] {
            return Err(ConfigError::Invalid(format!(
                "mbpo.rollout_schedule = {s:?}: min_epoch ({}) must be below max_epoch ({})",
                s[0], s[1]
            )));
        }
        if s[2] == 0 || s[3] == 0 {
            return Err(ConfigError::Invalid(format!(
                "mbpo.rollout_schedule = {s:?}: rollout lengths must be at least 1"
            )));
        }
        Ok(())
    }
}

impl MopoConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        at_least_one("mopo.rollout_length", self.rollout_length)?;
        at_least_one("mopo.rollout_batch_size", self.rollout_batch_size)?;
        at_least_one("mopo.rollout_every", self.rollout_every)?;
        at_least_one("mopo.retain_epochs", self.retain_epochs)
    }
}

impl PoloConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        at_least_one("polo.value_batch", self.value_batch)?;
        at_least_one("polo.update_every", self.update_every)?;
        at_least_one("polo.value_updates", self.value_updates)?;
        widths(&[&self.value_hidden])
    }
}

impl Config {
    /// Every float within its bounds, every section's own rules, then the rules that join
    /// sections.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.check_bounds()?;
        self.run.validate()?;
        self.env.validate()?;
        self.sac.validate()?;
        self.model.validate()?;
        self.planner.validate()?;
        self.safe.validate()?;
        self.crr.validate()?;
        self.plas.validate()?;
        self.ppo_lag.validate()?;
        self.cpo.validate()?;
        self.lbpo.validate()?;
        self.mbpo.validate()?;
        self.polo.validate()?;
        self.mopo.validate()?;
        let bad = |msg: String| Err(ConfigError::Invalid(msg));
        let r = &self.run;
        let p = &self.plas;
        if matches!(r.algo, Algo::Plas | Algo::LoopPlas) && p.vae_steps >= r.steps {
            return bad(format!(
                "PLAS trains its VAE alone for the first plas.vae_steps = {} of run.steps = {} gradient steps, which leaves none for the policy: raise --steps or lower plas.vae_steps",
                p.vae_steps, r.steps
            ));
        }
        if !r.algo.is_offline() && !self.offline.dataset.is_empty() {
            return bad(format!(
                "run.algo = `{}` learns online, but offline.dataset names a dataset ({}): drop --dataset (offline.dataset), or choose an offline algorithm ({})",
                r.algo,
                self.offline.dataset,
                Algo::list(Algo::offline())
            ));
        }
        if r.algo.needs_dataset() && self.offline.dataset.is_empty() {
            return bad(format!(
                "run.algo = `{}` learns from a dataset: pass --dataset FILE (offline.dataset)",
                r.algo
            ));
        }
        if r.algo == Algo::Polo && self.planner.horizon == 0 {
            return bad(
                "polo plans H imagined steps before its state value: planner.horizon must be at least 1"
                    .into(),
            );
        }
        let mopo = matches!(r.algo, Algo::Mopo | Algo::LoopMopo);
        if mopo && !self.model.learn_reward {
            return bad(format!(
                "{} trains SAC on the model's penalised rewards: set model.learn_reward = true",
                r.algo
            ));
        }
        if mopo && self.mopo.model_buffer_size() as u64 > 100_000_000 {
            return bad(format!(
                "the MOPO model buffer would hold {} rows (mopo.retain_epochs × mopo.rollout_length × mopo.rollout_batch_size), more than 10^8: lower one of them",
                self.mopo.model_buffer_size()
            ));
        }
        if r.algo == Algo::Mbpo {
            let rows = self.mbpo.model_buffer_size(1, self.model.train_every);
            if rows == 0 {
                return bad(format!(
                    "the MBPO model buffer would hold no rows (mbpo.retain_epochs × mbpo.rollout_batch_size × mbpo.epoch_length / model.train_every = 0): raise mbpo.epoch_length to at least model.train_every = {}",
                    self.model.train_every
                ));
            }
        }
        let plans_with_cem = self.planner.kind == PlannerKind::Cem || r.algo == Algo::Pets;
        if plans_with_cem && self.planner.cem_elites > self.planner.population {
            return bad(format!(
                "planner.cem_elites ({}) cannot exceed planner.population ({}) for CEM",
                self.planner.cem_elites, self.planner.population
            ));
        }
        Ok(())
    }
}
