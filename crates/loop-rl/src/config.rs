//! Every hyperparameter of a run, in one typed tree. The `Default` impls are the spec's defaults
//! (`shared/spec/LOOP.md`); presets and config files only override what they name. A config file
//! or `--set` key that does not exist is an error naming the nearest valid key.

use std::path::Path;

use serde::{Deserialize, Serialize};

/// Errors of configuration: unknown keys, wrong types, values out of range, unknown presets.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("unknown config key `{key}`{}", suggestion.as_ref().map(|s| format!("; did you mean `{s}`?")).unwrap_or_default())]
    UnknownKey {
        key: String,
        suggestion: Option<String>,
    },
    #[error("config key `{key}` expects {expected}, got {got}")]
    WrongType {
        key: String,
        expected: String,
        got: String,
    },
    #[error("invalid config value: {0}")]
    Invalid(String),
    #[error("`--set {0}` is not of the form section.key=value (e.g. --set planner.horizon=4)")]
    BadOverride(String),
    #[error("unknown preset `{name}`; known presets: {}", known.join(", "))]
    UnknownPreset { name: String, known: Vec<String> },
    #[error("cannot read config file {path}: {reason}")]
    File { path: String, reason: String },
}

/// One run: what to train, on what, for how long, and every learner's hyperparameters.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub run: RunConfig,
    pub env: EnvConfig,
    pub sac: SacConfig,
    pub model: ModelConfig,
    pub planner: PlannerConfig,
    pub safe: SafeConfig,
    pub offline: OfflineConfig,
    pub crr: CrrConfig,
    pub plas: PlasConfig,
    pub ppo_lag: PpoLagConfig,
}

/// The run's schedule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Algorithm: `loop-sac` (Algorithm 1: ARC acts, SAC learns the value), `sac`, `sac-evalloop`
    /// (SAC trains alone, ARC only evaluates), `pets` (CEM over H model rewards, no value),
    /// `safeloop` (LOOP-SAC with safeARC), `ppo-lag` (PPO-Lagrangian, on-policy), `random` (a
    /// uniform-random policy through the same loop and evaluation); offline, from
    /// `offline.dataset`: `crr`, `plas`, `loop-crr`, `loop-plas`.
    pub algo: String,
    /// Name of this variant in `loop-rl report` (empty: the algorithm's name), e.g. `loop-cem`
    /// for LOOP-SAC with `planner.kind = "cem"`.
    pub label: String,
    /// Master seed; every random stream (env, buffer, planner, init) is derived from it.
    pub seed: u64,
    /// Environment steps to train for (after action repeat).
    pub steps: usize,
    /// Evaluate every this many environment steps (and at the end).
    pub eval_every: usize,
    /// Deterministic evaluation episodes per evaluation, on a separate environment instance.
    pub eval_episodes: usize,
    /// Save a checkpoint every this many environment steps (and at the end).
    pub checkpoint_every: usize,
    /// CPU threads for the numerical kernels.
    pub threads: usize,
    /// Seconds between plain progress lines when the output is not a terminal.
    pub log_every_s: f64,
    /// Also save the agent without its replay buffer at every evaluation, under
    /// `policies/step-<N>/`: the policies `loop-rl dataset make` picks its behaviour policies from.
    pub policy_snapshots: bool,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            algo: "random".into(),
            label: String::new(),
            seed: 0,
            steps: 10_000,
            eval_every: 1_000,
            eval_episodes: 5,
            checkpoint_every: 5_000,
            threads: 2,
            log_every_s: 10.0,
            policy_snapshots: false,
        }
    }
}

/// The task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvConfig {
    /// Registry id with version (`loop-rl env list`).
    pub id: String,
    /// Repeat each action this many times, summing reward and cost (1: none; 5 on safety tasks).
    pub action_repeat: usize,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            id: "Pendulum-v1".into(),
            action_repeat: 1,
        }
    }
}

/// SAC (spec §2.2, appendix C.2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SacConfig {
    /// Hidden widths of the actor MLP (ReLU).
    pub actor_hidden: Vec<usize>,
    /// Hidden widths of each critic MLP (ReLU).
    pub critic_hidden: Vec<usize>,
    /// Adam learning rate of the actor (appendix: 3e-4; the reference code used 1e-3).
    pub actor_lr: f64,
    /// Adam learning rate of the critics.
    pub critic_lr: f64,
    /// Adam learning rate of log α.
    pub alpha_lr: f64,
    /// Minibatch size.
    pub batch_size: usize,
    /// Replay buffer capacity.
    pub buffer_size: usize,
    /// γ, the discount.
    pub gamma: f64,
    /// τ, the polyak factor of the target critics.
    pub tau: f64,
    /// Initial log α.
    pub init_log_alpha: f64,
    /// Learn α towards the target entropy (false: α fixed at exp(init_log_alpha)).
    pub learn_alpha: bool,
    /// Target entropy = −scale · |A|.
    pub target_entropy_scale: f64,
    /// Uniform-random actions for the first this many steps.
    pub start_steps: usize,
    /// Gradient steps per environment step.
    pub updates_per_step: f64,
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            actor_hidden: vec![256, 256],
            critic_hidden: vec![256, 256],
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            alpha_lr: 3e-4,
            batch_size: 256,
            buffer_size: 1_000_000,
            gamma: 0.99,
            tau: 0.005,
            init_log_alpha: 0.0,
            learn_alpha: true,
            target_entropy_scale: 1.0,
            start_steps: 1_000,
            updates_per_step: 1.0,
        }
    }
}

/// Offline training (spec §2.6): the fixed dataset. `run.steps` counts gradient steps and
/// `run.eval_every` gradient steps between evaluations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OfflineConfig {
    /// The dataset (D4RL .hdf5, Minari directory, .npz; `loop-rl dataset make` writes them).
    pub dataset: String,
    /// Next observation of a transition: `auto` (the file's next_observations when present) or
    /// `shifted` (observations[i + 1], D4RL's qlearning_dataset bit for bit).
    pub next_obs: String,
    /// LOOP offline (`loop-crr`, `loop-plas`): a model directory written by `loop-rl model fit`
    /// to plan with. Empty: the run fits the ensemble on the dataset before its first gradient
    /// step (Algorithm 2; the `model` section, to convergence by its early stopping).
    pub model: String,
}

impl Default for OfflineConfig {
    fn default() -> Self {
        Self {
            dataset: String::new(),
            next_obs: "auto".into(),
            model: String::new(),
        }
    }
}

/// PLAS (Zhou et al. 2020): a conditional VAE of the dataset's actions, a deterministic policy in
/// its latent space, TD3-style twin critics. Defaults are the PLAS authors' (their `main.py` and
/// `algos.py`: VAE 750×750 with latent 2·|A| trained 500k steps at lr 1e-4 with KL weight 0.5,
/// actor and critics 400×300, actor lr 1e-4, critic lr 1e-3, batch 100, λ = 0.75 soft clipped
/// double Q, latent actions in ±2, no perturbation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlasConfig {
    /// Hidden widths of the VAE's encoder and of its decoder (ReLU).
    pub vae_hidden: Vec<usize>,
    /// Latent dimension as a multiple of the action dimension.
    pub latent_factor: usize,
    pub vae_lr: f64,
    /// Weight of the KL term of the VAE loss (reconstruction MSE + this × KL).
    pub kl_weight: f64,
    /// Gradient steps that train the VAE alone before the policy learns; counted in `run.steps`.
    pub vae_steps: usize,
    /// Hidden widths of the latent policy (ReLU; output max_latent_action·tanh).
    pub actor_hidden: Vec<usize>,
    /// Hidden widths of each twin critic (ReLU).
    pub critic_hidden: Vec<usize>,
    pub actor_lr: f64,
    pub critic_lr: f64,
    pub batch_size: usize,
    pub gamma: f64,
    pub tau: f64,
    /// λ of the critic target λ·min(Q1', Q2') + (1 − λ)·max(Q1', Q2').
    pub lambda: f64,
    /// Bound of the latent actions.
    pub max_latent_action: f64,
    /// Φ of the perturbation layer (a residual Φ·tanh(·) on the decoded action); 0 turns it off.
    pub perturbation: f64,
    /// Hidden widths of the perturbation network on [s, decoded action] (ReLU).
    pub perturbation_hidden: Vec<usize>,
}

impl Default for PlasConfig {
    fn default() -> Self {
        Self {
            vae_hidden: vec![750, 750],
            latent_factor: 2,
            vae_lr: 1e-4,
            kl_weight: 0.5,
            vae_steps: 500_000,
            actor_hidden: vec![400, 300],
            critic_hidden: vec![400, 300],
            actor_lr: 1e-4,
            critic_lr: 1e-3,
            batch_size: 100,
            gamma: 0.99,
            tau: 0.005,
            lambda: 0.75,
            max_latent_action: 2.0,
            perturbation: 0.0,
            perturbation_hidden: vec![400, 300],
        }
    }
}

/// Critic-regularised regression (Wang et al. 2020): a TD critic and an actor trained by
/// advantage-weighted regression on the dataset's actions. Defaults follow d3rlpy's CRR
/// (learning rates 3e-4, β 1, 4 action samples, weights capped at 20), with SAC's network sizes,
/// batch and soft target updates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CrrConfig {
    /// Hidden widths of the actor MLP (ReLU, tanh-Gaussian head).
    pub actor_hidden: Vec<usize>,
    /// Hidden widths of each of the twin critics (ReLU).
    pub critic_hidden: Vec<usize>,
    pub actor_lr: f64,
    pub critic_lr: f64,
    pub batch_size: usize,
    /// γ, the discount.
    pub gamma: f64,
    /// τ, the polyak factor of the target critics.
    pub tau: f64,
    /// `exp`: w = min(exp(A/β), max_weight); `binary`: w = 1[A > 0].
    pub weight: String,
    /// β of the exponential weights.
    pub beta: f64,
    /// Cap of the exponential weights.
    pub max_weight: f64,
    /// m: policy samples whose mean Q is the baseline of the advantage A(s, a) = Q(s, a) − mean Q(s, a').
    pub action_samples: usize,
}

impl Default for CrrConfig {
    fn default() -> Self {
        Self {
            actor_hidden: vec![256, 256],
            critic_hidden: vec![256, 256],
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            batch_size: 256,
            gamma: 0.99,
            tau: 0.005,
            weight: "exp".into(),
            beta: 1.0,
            max_weight: 20.0,
            action_samples: 4,
        }
    }
}

/// The probabilistic dynamics ensemble (spec §2.3, appendix Table 2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// Members trained (the reference code trains 7).
    pub ensemble_size: usize,
    /// Members kept for planning, by hold-out MSE (Table 2: K = 5).
    pub elites: usize,
    /// Hidden widths (SiLU).
    pub hidden: Vec<usize>,
    /// Adam learning rate.
    pub lr: f64,
    /// Minibatch size per member.
    pub batch_size: usize,
    /// L2 weight decay per layer (hidden layers, then the output layer).
    pub weight_decay: Vec<f64>,
    /// Regress the reward as an extra output (false: use the task's reward function).
    pub learn_reward: bool,
    /// Lower bound of the log-variance (double-softplus soft clamp).
    pub logvar_min: f64,
    /// Upper bound of the log-variance.
    pub logvar_max: f64,
    /// Learn the log-variance bounds instead of keeping them fixed.
    pub learn_logvar_bounds: bool,
    /// Share of the buffer held out to measure the model (a fresh draw at every training call).
    pub holdout_ratio: f64,
    /// Cap on the hold-out rows, so the cost of measuring stays bounded.
    pub max_holdout: usize,
    /// Stop when no member improved its hold-out MSE by more than `improvement` for this many epochs.
    pub patience: usize,
    /// Relative hold-out improvement that counts as progress for early stopping (0.01 = 1 %);
    /// restore-best keeps any improvement.
    pub improvement: f64,
    /// Cap on epochs per training call (0: none, the default: the appendix trains "till
    /// convergence" and the authors' code has no cap). A fit that a cap ends, not early
    /// stopping, says so in the log.
    pub max_epochs: usize,
    /// Cap on minibatch updates per training call (0: none, the spec's schedule). With a cap the
    /// cost of a refit stops growing with the buffer: the last epoch may be cut short, and the
    /// hold-out is measured and early stopping applied at that point as at an epoch's end.
    /// A departure from the spec (whole buffer until early stopping), for long online runs.
    pub max_updates: usize,
    /// Restore each member's best hold-out weights after training (false: the reference code).
    pub restore_best: bool,
    /// K_m: retrain the ensemble every this many environment steps.
    pub train_every: usize,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            ensemble_size: 7,
            elites: 5,
            hidden: vec![200, 200, 200, 200],
            lr: 1e-3,
            batch_size: 256,
            weight_decay: vec![2.5e-5, 5e-5, 7.5e-5, 7.5e-5, 1e-4],
            learn_reward: true,
            logvar_min: -10.0,
            logvar_max: 0.5,
            learn_logvar_bounds: false,
            holdout_ratio: 0.2,
            max_holdout: 5_000,
            patience: 5,
            improvement: 0.01,
            max_epochs: 0,
            max_updates: 0,
            restore_best: true,
            train_every: 250,
        }
    }
}

/// Which trajectory optimiser plans.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlannerKind {
    /// Actor Regularized Control (Algorithm 3).
    Arc,
    /// Cross-entropy method (top-k elites, no actor).
    Cem,
    /// Model predictive path integral (Gaussian prior, no actor).
    Mppi,
}

/// Which critic value ends an imagined trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TerminalQ {
    /// The first critic (the reference code).
    Q1,
    /// The minimum of the twin critics.
    Min,
    /// The mean of the twin critics.
    Mean,
}

/// How the last slot of the shifted warm start is filled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ShiftFill {
    /// Repeat the last action (the reference code).
    Repeat,
    /// Zero (mbrl-lib).
    Zero,
}

/// Where ARC's actor noise σ (`planner.actor_noise_std`) enters the actor candidates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ActorNoise {
    /// The actor is rolled through the model noise-free and N(0, σ²) is added to the whole
    /// action sequence afterwards (the authors' offline ARC, for which Table 4's σ was tuned).
    Sequence,
    /// Each step's actor action is perturbed before it is rolled through the model, so later
    /// actions react to the perturbed states.
    Rollout,
}

/// Which action ARC executes during training.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrainAction {
    /// Draw one candidate with probability w and execute its first action (the reference code).
    Sample,
    /// The first action of the weighted mean μ.
    Mean,
}

/// How ARC's ⌊β·N⌋ actor candidates are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActorCandidates {
    /// Every one from the deterministic actor (spec §2.4 step 2; the authors' ARC).
    Deterministic,
    /// The first from the deterministic actor, the others each from its own rollout of the
    /// stochastic actor (the authors' safeARC, whose 4 stochastic rows were one broadcast sample;
    /// here each is drawn independently).
    OneDeterministic,
}

/// The pessimism statistic that `planner.beta_pess` multiplies (offline ARC).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Pessimism {
    /// The variance across members of the per-member mean return (Algorithm 3 line 25, spec
    /// §2.4 step 5): score = mean − β_pess · Var_k(mean_p R).
    #[default]
    MemberVariance,
    /// The standard deviation over the particles of each member (the authors' code, on which
    /// Table 4's β_pess were tuned), averaged over members: score = mean_k(mean_p R − β_pess ·
    /// std_p R). The authors' code kept only the last member's term; this averages all.
    ParticleStd,
}

impl Pessimism {
    /// The config spelling (`member-variance`, `particle-std`).
    pub fn as_str(self) -> &'static str {
        match self {
            Pessimism::MemberVariance => "member-variance",
            Pessimism::ParticleStd => "particle-std",
        }
    }
}

impl std::str::FromStr for Pessimism {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        [Pessimism::MemberVariance, Pessimism::ParticleStd]
            .into_iter()
            .find(|p| p.as_str() == s)
            .ok_or_else(|| {
                format!("`{s}` is not a pessimism statistic: use member-variance or particle-std")
            })
    }
}

/// The planner (spec §2.4, appendix Table 3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// `arc`, `cem` or `mppi`.
    pub kind: PlannerKind,
    /// H, the planning horizon. 0: no planning, the actor itself acts (appendix B.3's special
    /// case: stochastic in training, its mean in evaluation; ARC with an actor only).
    pub horizon: usize,
    /// N, Gaussian candidates per iteration.
    pub population: usize,
    /// P, particles per candidate.
    pub particles: usize,
    /// Iterations of importance sampling per environment step.
    pub iterations: usize,
    /// β in Algorithm 3: ⌊β·N⌋ candidates are drawn from the actor.
    pub actor_fraction: f64,
    /// false (spec §2.4 step 3, the authors' code): N Gaussian candidates plus the ⌊β·N⌋ actor
    /// ones. true: N candidates in all, ⌊β·N⌋ of them from the actor (the mixture prior
    /// β·π + (1−β)·N(μ, σ) taken literally). Either way β = 1, the pure actor prior (D.5.3,
    /// offline ARC), leaves only the N actor candidates.
    pub population_includes_actor: bool,
    /// η, the temperature of the weights exp((R − max R)/η).
    pub temperature: f64,
    /// α: weight of the previous iterate's variance.
    pub momentum: f64,
    /// Weight of the previous iterate's mean (0: the reference code).
    pub mean_momentum: f64,
    /// The terminal value: `q1`, `min` or `mean`.
    pub terminal_q: TerminalQ,
    /// Discount the imagined rewards with γ (false: the reference code).
    pub discount: bool,
    /// Warm-start fill of the last slot: `repeat` or `zero`.
    pub shift_fill: ShiftFill,
    /// Action executed in training: `sample` or `mean`.
    pub train_action: TrainAction,
    /// β_pess: subtract this times the variance across members of the per-member mean return.
    pub beta_pess: f64,
    /// Compute only the elite members.
    pub elites_only: bool,
    /// CEM: candidates kept as elites per iteration (20: the authors' config for CEM and
    /// PETS-restricted, `mpc_config.CEM.num_elites`).
    pub cem_elites: usize,
    /// σ of the Gaussian noise added to actor candidates (offline ARC).
    pub actor_noise_std: f64,
    /// Where that noise enters: `sequence` (the authors' code) or `rollout`.
    pub actor_noise: ActorNoise,
    /// How the actor candidates are drawn: `deterministic` (default) or `one-deterministic`
    /// (the authors' safeARC: one deterministic, the rest from the stochastic actor).
    pub actor_candidates: ActorCandidates,
    /// The statistic β_pess multiplies: `member-variance` (the appendix, default) or
    /// `particle-std` (the authors' code).
    pub pessimism: Pessimism,
    /// β of the authors' offline action smoothing (0: off, the default): each candidate's
    /// action t becomes (1 − β)·a_t + β·(the previous step's plan at slot min(t, H − 2)), from
    /// the second step of an episode on, with H ≥ 2.
    pub action_smoothing: f64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            kind: PlannerKind::Arc,
            horizon: 3,
            population: 100,
            particles: 4,
            iterations: 5,
            actor_fraction: 0.05,
            population_includes_actor: false,
            temperature: 1.0,
            momentum: 0.1,
            mean_momentum: 0.0,
            terminal_q: TerminalQ::Q1,
            discount: true,
            shift_fill: ShiftFill::Repeat,
            train_action: TrainAction::Sample,
            beta_pess: 0.0,
            elites_only: true,
            cem_elites: 20,
            actor_noise_std: 0.0,
            actor_noise: ActorNoise::Sequence,
            actor_candidates: ActorCandidates::Deterministic,
            pessimism: Pessimism::MemberVariance,
            action_smoothing: 0.0,
        }
    }
}

/// safeARC (spec §2.7, Algorithm 4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafeConfig {
    /// d0: threshold on the worst-case H-step cost of a candidate.
    pub cost_threshold: f64,
    /// m: fewer safe candidates than this and ARC minimises cost instead.
    pub min_safe: usize,
    /// Scale of the task's cost on predicted observations (Safety Gym: the hazards' penetration
    /// depth; Drift: the environment's 0/1 cost).
    pub cost_scale: f64,
    /// Discount the H-step cost by γ^{t−1} as Algorithm 4 (appendix B.3) writes it; false sums
    /// it plainly, as the authors' code does.
    pub discount_cost: bool,
    /// Count the cost of the current state s_1 too: C = Σ_{t=1}^{H} γ^{t−1} ĉ(s_t), as
    /// Algorithm 4 and the authors' code do (default). false: only the H − 1 predicted states,
    /// Σ_{t=1}^{H−1} γ^{t−1} c(s_{t+1}) (the rule before; it differs when the robot already
    /// stands in a hazard).
    pub cost_includes_current_state: bool,
    /// The action safeARC executes in training: `mean`, the first action of μ_T (Algorithm 4
    /// outputs μ_T and the authors' safeARC returns it; default), or `sample` (ARC's rule: a
    /// candidate drawn by weight).
    pub train_action: TrainAction,
    /// The authors' adaptive iterations: after iteration 5 (and every 6th after it) the variance
    /// restarts at 1.5^k × its initial value, and from iteration 6 on safeARC stops as soon as at
    /// least `min_safe` candidates are safe; `planner.iterations` stays the cap. false (default):
    /// `planner.iterations` every step, as Algorithm 4 and appendix C.4 (8 iterations) say.
    pub adaptive_iterations: bool,
}

impl Default for SafeConfig {
    fn default() -> Self {
        Self {
            cost_threshold: 0.2,
            min_safe: 10,
            cost_scale: 10.0,
            discount_cost: true,
            cost_includes_current_state: true,
            train_action: TrainAction::Mean,
            adaptive_iterations: false,
        }
    }
}

/// PPO-Lagrangian, the on-policy constrained baseline (`--algo ppo-lag`). Defaults are
/// OmniSafe's `PPOLag` (configs/on-policy/PPOLag.yaml): actor and critics [64, 64] tanh,
/// 2048 steps per epoch, 40 passes of minibatch 64 with a KL early stop at 0.02, cost limit 25
/// per episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoLagConfig {
    /// Hidden widths of the actor mean and of both critics (tanh).
    pub hidden: Vec<usize>,
    /// Adam learning rate of the actor (mean and log-std).
    pub actor_lr: f64,
    /// Adam learning rate of the reward and cost critics.
    pub critic_lr: f64,
    /// The actor's learning rate falls linearly to 0 over the run's epochs.
    pub lr_decay: bool,
    /// Environment steps collected per update.
    pub steps_per_epoch: usize,
    /// Passes over the epoch's data per update (fewer when the KL stop fires).
    pub update_iters: usize,
    /// Minibatch size of the passes.
    pub batch_size: usize,
    /// ε of the clipped surrogate.
    pub clip: f64,
    /// Stop an update's passes once the mean KL(old ‖ new) exceeds this (0: never).
    pub target_kl: f64,
    /// Gradient-norm clip of each network's step.
    pub max_grad_norm: f64,
    /// Coefficient of the critics' summed squared parameters in their loss.
    pub critic_l2: f64,
    /// γ and GAE λ of the reward.
    pub gamma: f64,
    pub gae_lambda: f64,
    /// γ and GAE λ of the cost.
    pub cost_gamma: f64,
    pub cost_gae_lambda: f64,
    /// Standardise reward advantages and centre cost advantages per epoch.
    pub standardize_advantages: bool,
    /// Initial log-std of the Gaussian policy.
    pub init_log_std: f64,
    /// Entropy bonus of the actor loss.
    pub entropy_coef: f64,
    /// Normalise observations by their running mean and std.
    pub obs_normalize: bool,
    /// d: the episode cost the Lagrange multiplier enforces.
    pub cost_limit: f64,
    /// Initial Lagrange multiplier λ.
    pub lambda_init: f64,
    /// Adam learning rate of λ.
    pub lambda_lr: f64,
}

impl Default for PpoLagConfig {
    fn default() -> Self {
        Self {
            hidden: vec![64, 64],
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            lr_decay: true,
            steps_per_epoch: 2048,
            update_iters: 40,
            batch_size: 64,
            clip: 0.2,
            target_kl: 0.02,
            max_grad_norm: 40.0,
            critic_l2: 0.001,
            gamma: 0.99,
            gae_lambda: 0.95,
            cost_gamma: 0.99,
            cost_gae_lambda: 0.95,
            standardize_advantages: true,
            init_log_std: 0.0,
            entropy_coef: 0.0,
            obs_normalize: true,
            cost_limit: 25.0,
            lambda_init: 0.001,
            lambda_lr: 0.035,
        }
    }
}

/// The algorithms `run.algo` accepts.
pub const ALGOS: &[&str] = &[
    "random",
    "sac",
    "loop-sac",
    "sac-evalloop",
    "pets",
    "safeloop",
    "ppo-lag",
    "crr",
    "plas",
    "loop-crr",
    "loop-plas",
];

/// The algorithms that learn from `offline.dataset` instead of interacting.
pub const OFFLINE_ALGOS: &[&str] = &["crr", "plas", "loop-crr", "loop-plas"];

/// The offline algorithms that plan with ARC-offline (Algorithm 2) on top of a base learner.
pub const OFFLINE_LOOP_ALGOS: &[&str] = &["loop-crr", "loop-plas"];

/// Appendix C.3, Table 4: ARC-offline's settings per dataset, found by the authors' grid search.
/// (base, task family, dataset kind, h, 1/η, β_pess, σ). The table lists 1/η, the factor of R in
/// the authors' weights exp((1/η)(R − max R)); `planner.temperature` is η.
pub const TABLE4: &[(&str, &str, &str, usize, f64, f64, f64)] = &[
    ("crr", "hopper", "random", 2, 10.0, 0.5, 0.4),
    ("crr", "halfcheetah", "random", 2, 0.01, 5.0, 0.4),
    ("crr", "walker2d", "random", 4, 3.0, 0.0, 0.05),
    ("crr", "hopper", "medium", 2, 3.0, 1.0, 0.01),
    ("crr", "halfcheetah", "medium", 2, 0.01, 0.0, 0.01),
    ("crr", "walker2d", "medium", 2, 0.1, 0.5, 0.05),
    ("crr", "hopper", "medium-replay", 4, 0.03, 0.5, 0.01),
    ("crr", "halfcheetah", "medium-replay", 2, 1.0, 0.5, 0.01),
    ("crr", "walker2d", "medium-replay", 4, 1.0, 0.5, 0.1),
    ("crr", "hopper", "medium-expert", 4, 0.1, 1.0, 0.05),
    ("crr", "halfcheetah", "medium-expert", 2, 0.01, 5.0, 0.01),
    ("crr", "walker2d", "medium-expert", 4, 0.01, 1.0, 0.01),
    ("plas", "hopper", "random", 4, 3.0, 0.5, 0.4),
    ("plas", "halfcheetah", "random", 2, 1.0, 0.0, 0.01),
    ("plas", "walker2d", "random", 10, 10.0, 0.0, 0.05),
    ("plas", "hopper", "medium", 2, 10.0, 0.5, 0.01),
    ("plas", "halfcheetah", "medium", 2, 0.01, 1.0, 0.01),
    ("plas", "walker2d", "medium", 4, 3.0, 0.0, 0.01),
    ("plas", "hopper", "medium-replay", 2, 3.0, 1.0, 0.01),
    ("plas", "halfcheetah", "medium-replay", 2, 0.03, 5.0, 0.01),
    ("plas", "walker2d", "medium-replay", 4, 0.01, 0.5, 0.01),
    ("plas", "hopper", "medium-expert", 4, 0.1, 5.0, 0.01),
    ("plas", "halfcheetah", "medium-expert", 2, 0.01, 0.5, 0.05),
    ("plas", "walker2d", "medium-expert", 2, 10.0, 1.0, 0.01),
];

/// ARC-offline without a Table 4 entry: Table 4's most common h, β_pess and σ, and η = 1.
pub const ARC_OFFLINE_DEFAULT: (usize, f64, f64, f64) = (2, 1.0, 0.5, 0.01);

/// The ARC-offline planner section (β = 1, one iteration) with horizon `h`, 1/η, β_pess and σ.
pub fn arc_offline_toml(h: usize, inv_eta: f64, beta_pess: f64, sigma: f64) -> String {
    format!(
        "[planner]\nkind = \"arc\"\nactor_fraction = 1.0\niterations = 1\nhorizon = {h}\n\
         temperature = {:?}\nbeta_pess = {beta_pess:?}\nactor_noise_std = {sigma:?}\n",
        1.0 / inv_eta
    )
}

/// The name of the Table 4 preset of `algo` (`loop-crr`, `loop-plas`) on a dataset of `kind` for
/// task `env_id` (e.g. `loop-crr/hopper-medium`), when Table 4 has one.
pub fn table4_preset(algo: &str, env_id: &str, kind: &str) -> Option<String> {
    let base = algo.strip_prefix("loop-")?;
    let family = env_id.split("-v").next()?.to_ascii_lowercase();
    TABLE4
        .iter()
        .find(|(b, f, k, ..)| *b == base && *f == family && *k == kind)
        .map(|(_, f, k, ..)| format!("loop-{base}/{f}-{k}"))
}

/// Every Table 4 preset: (name, description, TOML).
pub fn table4_presets() -> Vec<(String, String, String)> {
    TABLE4
        .iter()
        .map(|&(base, family, kind, h, inv_eta, bp, sigma)| {
            (
                format!("loop-{base}/{family}-{kind}"),
                format!(
                    "ARC-offline on LOOP-{} for {family}-{kind} (Table 4): h {h}, 1/η {inv_eta}, β_pess {bp}, σ {sigma}",
                    base.to_ascii_uppercase()
                ),
                arc_offline_toml(h, inv_eta, bp, sigma),
            )
        })
        .chain(std::iter::once({
            let (h, inv_eta, bp, sigma) = ARC_OFFLINE_DEFAULT;
            (
                "arc-offline".to_string(),
                format!(
                    "ARC-offline (β = 1, one iteration) with h {h}, 1/η {inv_eta}, β_pess {bp}, σ {sigma}"
                ),
                arc_offline_toml(h, inv_eta, bp, sigma),
            )
        }))
        .collect()
}

/// Named partial configs: (name, what it is, TOML).
pub const PRESETS: &[(&str, &str, &str)] = &[
    (
        "pendulum",
        "Pendulum-v1, 10k steps, evaluation every 1k",
        include_str!("../presets/pendulum.toml"),
    ),
    (
        "mountaincar",
        "MountainCarContinuous-v0, 50k steps",
        include_str!("../presets/mountaincar.toml"),
    ),
    (
        "halfcheetah",
        "HalfCheetah-v5, 100k steps, Table 3 ARC settings",
        include_str!("../presets/halfcheetah.toml"),
    ),
    (
        "hopper",
        "Hopper-v5, 100k steps, Table 3 ARC settings",
        include_str!("../presets/hopper.toml"),
    ),
    (
        "walker2d",
        "Walker2d-v5, 100k steps, Table 3 ARC settings",
        include_str!("../presets/walker2d.toml"),
    ),
    (
        "ant",
        "AntTruncatedObs-v5, 100k steps, Table 3 ARC settings",
        include_str!("../presets/ant.toml"),
    ),
    (
        "humanoid",
        "HumanoidTruncatedObs-v5, 100k steps, Table 3 ARC settings",
        include_str!("../presets/humanoid.toml"),
    ),
    (
        "swimmer",
        "SwimmerFixed-v5 (the authors' fixed swimmer), 100k steps, Table 3 ARC settings",
        include_str!("../presets/swimmer.toml"),
    ),
    (
        "pengoal",
        "PenGoal-v1 (Adroit pen, goals 0.7 + N(0, 0.1), 100-step episodes), 100k steps, Table 3 ARC settings",
        include_str!("../presets/pengoal.toml"),
    ),
    (
        "claw",
        "Claw-v1 (PDDM's D'Claw turning a valve, 500-step episodes), 100k steps, Table 3 ARC settings",
        include_str!("../presets/claw.toml"),
    ),
    (
        "invertedpendulum",
        "InvertedPendulum-v5, 10k steps",
        include_str!("../presets/invertedpendulum.toml"),
    ),
    (
        "safety-pointgoal1",
        "SafetyPointGoal1-v0-loop (ego obs, action repeat 5), 50k steps, safeARC H 8, 8 iterations",
        include_str!("../presets/safety-pointgoal1.toml"),
    ),
    (
        "safety-pointgoal1-ppo-lag",
        "PPO-Lagrangian (OmniSafe defaults) on SafetyPointGoal1-v0-loop, 200k steps (1M env steps), cost limit 1.9 = safeLOOP's asymptotic cost (appendix C.4)",
        include_str!("../presets/safety-pointgoal1-ppo-lag.toml"),
    ),
    (
        "safety-pointgoal1-ppo-lag-25",
        "As safety-pointgoal1-ppo-lag with Safety-Gymnasium's benchmark cost limit 25",
        include_str!("../presets/safety-pointgoal1-ppo-lag-25.toml"),
    ),
    (
        "safety-drift",
        "Drift-v0-loop (the RC car, 6-D state observation, cost outside the circle's band), 30k steps, safeARC H 8, 8 iterations",
        include_str!("../presets/safety-drift.toml"),
    ),
    (
        "safety-cargoal1",
        "SafetyCarGoal1-v0-loop (ego obs, action repeat 5), 50k steps, safeARC H 8, 8 iterations",
        include_str!("../presets/safety-cargoal1.toml"),
    ),
];

/// Builds a config in layers: defaults ← preset ← file ← overrides, each checked against the schema.
#[derive(Debug, Clone)]
pub struct ConfigBuilder {
    table: toml::Table,
}

impl Default for ConfigBuilder {
    fn default() -> Self {
        Self::new()
    }
}

impl ConfigBuilder {
    pub fn new() -> Self {
        Self { table: schema() }
    }

    /// Applies a named preset.
    pub fn preset(self, name: &str) -> Result<Self, ConfigError> {
        let text = match PRESETS.iter().find(|(n, _, _)| *n == name) {
            Some((_, _, text)) => text.to_string(),
            None => table4_presets()
                .into_iter()
                .find(|(n, _, _)| n == name)
                .map(|(_, _, text)| text)
                .ok_or_else(|| ConfigError::UnknownPreset {
                    name: name.to_string(),
                    known: PRESETS
                        .iter()
                        .map(|(n, _, _)| n.to_string())
                        .chain(table4_presets().into_iter().map(|(n, _, _)| n))
                        .collect(),
                })?,
        };
        self.toml_str(&text)
            .map_err(|e| ConfigError::Invalid(format!("preset `{name}`: {e}")))
    }

    /// Applies a TOML file.
    pub fn file(self, path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::File {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        self.toml_str(&text).map_err(|e| match e {
            ConfigError::Invalid(msg) => ConfigError::File {
                path: path.display().to_string(),
                reason: msg,
            },
            other => other,
        })
    }

    /// Applies TOML text.
    pub fn toml_str(mut self, text: &str) -> Result<Self, ConfigError> {
        let user: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| ConfigError::Invalid(one_line(&e.to_string())))?;
        merge(&mut self.table, user, "")?;
        Ok(self)
    }

    /// Applies one `section.key=value` override; the value is TOML (`4`, `true`, `[1, 2]`) or else
    /// a bare string (`cem`).
    pub fn set(mut self, assignment: &str) -> Result<Self, ConfigError> {
        let (path, raw) = assignment
            .split_once('=')
            .ok_or_else(|| ConfigError::BadOverride(assignment.to_string()))?;
        let path = path.trim();
        let raw = raw.trim();
        if path.is_empty() || path.split('.').any(str::is_empty) {
            return Err(ConfigError::BadOverride(assignment.to_string()));
        }
        let value = parse_value(raw);
        let mut nested = toml::Table::new();
        let mut keys: Vec<&str> = path.split('.').collect();
        let last = keys.pop().expect("non-empty path");
        let mut cursor = &mut nested;
        for key in keys {
            cursor = cursor
                .entry(key)
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                .as_table_mut()
                .expect("fresh table");
        }
        cursor.insert(last.to_string(), value);
        merge(&mut self.table, nested, "")?;
        Ok(self)
    }

    /// Sets a typed value by path (used for dedicated CLI flags such as `--steps`).
    pub fn set_value(self, path: &str, value: impl Into<toml::Value>) -> Result<Self, ConfigError> {
        let value: toml::Value = value.into();
        self.set(&format!("{path}={value}"))
    }

    /// The config as the layers so far make it, without the range checks of [`Self::build`]
    /// (to see which algorithm and dataset a description names before resolving it).
    pub fn peek(&self) -> Result<Config, ConfigError> {
        self.table
            .clone()
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::Invalid(one_line(&e.to_string())))
    }

    /// The checked config.
    pub fn build(self) -> Result<Config, ConfigError> {
        let config: Config = self
            .table
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::Invalid(one_line(&e.to_string())))?;
        config.validate()?;
        Ok(config)
    }
}

fn parse_value(raw: &str) -> toml::Value {
    format!("v = {raw}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.to_string()))
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// The default config as a TOML table: the schema every input is checked against.
pub fn schema() -> toml::Table {
    toml::Table::try_from(Config::default()).expect("the default config serialises")
}

/// Every key path of the schema (`planner.horizon`, …).
pub fn key_paths() -> Vec<String> {
    let mut out = Vec::new();
    for (section, table) in schema() {
        if let toml::Value::Table(table) = table {
            for key in table.keys() {
                out.push(format!("{section}.{key}"));
            }
        }
    }
    out
}

fn nearest(key: &str, prefix: &str, candidates: impl Iterator<Item = String>) -> Option<String> {
    let full = format!("{prefix}{key}");
    let mut best: Option<(f64, String)> = None;
    for c in candidates.chain(key_paths()) {
        let score = strsim::normalized_damerau_levenshtein(&full, &c).max(
            strsim::normalized_damerau_levenshtein(key, c.rsplit('.').next().unwrap_or(&c)),
        );
        if best.as_ref().is_none_or(|(s, _)| score > *s) {
            best = Some((score, c));
        }
    }
    best.filter(|(s, _)| *s >= 0.5).map(|(_, c)| c)
}

fn type_name(v: &toml::Value) -> &'static str {
    match v {
        toml::Value::String(_) => "a string",
        toml::Value::Integer(_) => "an integer",
        toml::Value::Float(_) => "a number",
        toml::Value::Boolean(_) => "a boolean",
        toml::Value::Datetime(_) => "a date",
        toml::Value::Array(_) => "a list",
        toml::Value::Table(_) => "a table",
    }
}

fn describe(v: &toml::Value) -> String {
    match v {
        toml::Value::Table(_) => "a table".into(),
        other => format!("{} ({other})", type_name(other)),
    }
}

/// Merges `user` into `base` (the schema-shaped table), rejecting unknown keys and wrong types.
fn merge(base: &mut toml::Table, user: toml::Table, prefix: &str) -> Result<(), ConfigError> {
    for (key, value) in user {
        let path = format!("{prefix}{key}");
        let Some(slot) = base.get_mut(&key) else {
            let siblings = base
                .keys()
                .map(|k| format!("{prefix}{k}"))
                .collect::<Vec<_>>();
            return Err(ConfigError::UnknownKey {
                suggestion: nearest(&key, prefix, siblings.into_iter()),
                key: path,
            });
        };
        *slot = match (&*slot, value) {
            (toml::Value::Table(_), toml::Value::Table(inner)) => {
                let toml::Value::Table(t) = slot else {
                    unreachable!()
                };
                merge(t, inner, &format!("{path}."))?;
                continue;
            }
            (toml::Value::Float(_), toml::Value::Integer(i)) => toml::Value::Float(i as f64),
            // Every integer key is a count, a size or a seed.
            (toml::Value::Integer(_), toml::Value::Integer(i)) if i < 0 => {
                return Err(negative(&path, i));
            }
            (toml::Value::Array(default), toml::Value::Array(items)) => {
                let items = coerce_array(default.first(), items, &path)?;
                toml::Value::Array(items)
            }
            (d, v) if std::mem::discriminant(d) == std::mem::discriminant(&v) => v,
            (d, v) => {
                return Err(ConfigError::WrongType {
                    key: path,
                    expected: type_name(d).into(),
                    got: describe(&v),
                });
            }
        };
    }
    Ok(())
}

fn negative(path: &str, got: i64) -> ConfigError {
    ConfigError::Invalid(format!(
        "config key `{path}` must be a non-negative integer, got {got}"
    ))
}

fn coerce_array(
    example: Option<&toml::Value>,
    items: Vec<toml::Value>,
    path: &str,
) -> Result<Vec<toml::Value>, ConfigError> {
    let Some(example) = example else {
        return Ok(items);
    };
    items
        .into_iter()
        .map(|v| match (example, v) {
            (toml::Value::Float(_), toml::Value::Integer(i)) => Ok(toml::Value::Float(i as f64)),
            (toml::Value::Integer(_), toml::Value::Integer(i)) if i < 0 => Err(negative(path, i)),
            (e, v) if std::mem::discriminant(e) == std::mem::discriminant(&v) => Ok(v),
            (e, v) => Err(ConfigError::WrongType {
                key: path.to_string(),
                expected: format!(
                    "a list of {}s",
                    &type_name(e)[type_name(e).find(' ').map_or(0, |i| i + 1)..]
                ),
                got: format!("an element that is {}", describe(&v)),
            }),
        })
        .collect()
}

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
    fn check_bounds(&self) -> Result<(), ConfigError> {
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

impl Config {
    /// Range checks that the types alone do not express.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.check_bounds()?;
        let bad = |msg: String| Err(ConfigError::Invalid(msg));
        let r = &self.run;
        if !ALGOS.contains(&r.algo.as_str()) {
            return bad(format!(
                "run.algo = `{}` is not an algorithm; known: {}",
                r.algo,
                ALGOS.join(", ")
            ));
        }
        for (key, v) in [
            ("run.steps", r.steps),
            ("run.eval_every", r.eval_every),
            ("run.eval_episodes", r.eval_episodes),
            ("run.checkpoint_every", r.checkpoint_every),
            ("run.threads", r.threads),
            ("env.action_repeat", self.env.action_repeat),
            ("sac.batch_size", self.sac.batch_size),
            ("crr.batch_size", self.crr.batch_size),
            ("crr.action_samples", self.crr.action_samples),
            ("plas.batch_size", self.plas.batch_size),
            ("plas.latent_factor", self.plas.latent_factor),
            ("sac.buffer_size", self.sac.buffer_size),
            ("model.ensemble_size", self.model.ensemble_size),
            ("model.elites", self.model.elites),
            ("model.batch_size", self.model.batch_size),
            ("model.train_every", self.model.train_every),
            ("planner.population", self.planner.population),
            ("planner.particles", self.planner.particles),
            ("planner.iterations", self.planner.iterations),
            ("planner.cem_elites", self.planner.cem_elites),
            ("ppo_lag.steps_per_epoch", self.ppo_lag.steps_per_epoch),
            ("ppo_lag.update_iters", self.ppo_lag.update_iters),
            ("ppo_lag.batch_size", self.ppo_lag.batch_size),
        ] {
            if v == 0 {
                return bad(format!("{key} must be at least 1"));
            }
        }
        if !(r.log_every_s.is_finite() && r.log_every_s > 0.0) {
            return bad("run.log_every_s must be a positive number of seconds".into());
        }
        if self.model.elites > self.model.ensemble_size {
            return bad(format!(
                "model.elites ({}) cannot exceed model.ensemble_size ({})",
                self.model.elites, self.model.ensemble_size
            ));
        }
        if self.model.weight_decay.len() != self.model.hidden.len() + 1 {
            return bad(format!(
                "model.weight_decay needs one value per layer: {} hidden layers + the output = {}, got {}",
                self.model.hidden.len(),
                self.model.hidden.len() + 1,
                self.model.weight_decay.len()
            ));
        }
        if self.crr.weight != "exp" && self.crr.weight != "binary" {
            return bad(format!(
                "crr.weight = `{}`: use `exp` (min(exp(A/β), max_weight)) or `binary` (1[A > 0])",
                self.crr.weight
            ));
        }
        if !(self.crr.beta > 0.0 && self.crr.max_weight > 0.0) {
            return bad("crr.beta and crr.max_weight must be positive".into());
        }
        let p = &self.plas;
        if ["plas", "loop-plas"].contains(&r.algo.as_str()) && p.vae_steps >= r.steps {
            return bad(format!(
                "PLAS trains its VAE alone for the first plas.vae_steps = {} of run.steps = {} gradient steps, which leaves none for the policy: raise --steps or lower plas.vae_steps",
                p.vae_steps, r.steps
            ));
        }
        for (key, v) in [
            ("plas.vae_lr", p.vae_lr),
            ("plas.actor_lr", p.actor_lr),
            ("plas.critic_lr", p.critic_lr),
            ("plas.max_latent_action", p.max_latent_action),
            ("crr.actor_lr", self.crr.actor_lr),
            ("crr.critic_lr", self.crr.critic_lr),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{key} = {v} must be a positive number"));
            }
        }
        for (key, v) in [
            ("plas.kl_weight", p.kl_weight),
            ("plas.perturbation", p.perturbation),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{key} = {v} must be a non-negative number"));
            }
        }
        for (key, v) in [
            ("plas.gamma", p.gamma),
            ("plas.tau", p.tau),
            ("plas.lambda", p.lambda),
            ("crr.gamma", self.crr.gamma),
            ("crr.tau", self.crr.tau),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(format!("{key} = {v} must lie in [0, 1]"));
            }
        }
        if [
            &p.vae_hidden,
            &p.actor_hidden,
            &p.critic_hidden,
            &p.perturbation_hidden,
            &self.crr.actor_hidden,
            &self.crr.critic_hidden,
        ]
        .iter()
        .any(|h| h.contains(&0))
        {
            return bad("hidden layer widths must be at least 1".into());
        }
        if self.offline.next_obs != "auto" && self.offline.next_obs != "shifted" {
            return bad(format!(
                "offline.next_obs = `{}`: use `auto` or `shifted`",
                self.offline.next_obs
            ));
        }
        if !OFFLINE_ALGOS.contains(&r.algo.as_str()) && !self.offline.dataset.is_empty() {
            return bad(format!(
                "run.algo = `{}` learns online, but offline.dataset names a dataset ({}): drop --dataset (offline.dataset), or choose an offline algorithm ({})",
                r.algo,
                self.offline.dataset,
                OFFLINE_ALGOS.join(", ")
            ));
        }
        if OFFLINE_ALGOS.contains(&r.algo.as_str()) && self.offline.dataset.is_empty() {
            return bad(format!(
                "run.algo = `{}` learns from a dataset: pass --dataset FILE (offline.dataset)",
                r.algo
            ));
        }
        if self.model.logvar_min >= self.model.logvar_max {
            return bad("model.logvar_min must be below model.logvar_max".into());
        }
        let plans_with_cem = self.planner.kind == PlannerKind::Cem || r.algo == "pets";
        if plans_with_cem && self.planner.cem_elites > self.planner.population {
            return bad(format!(
                "planner.cem_elites ({}) cannot exceed planner.population ({}) for CEM",
                self.planner.cem_elites, self.planner.population
            ));
        }
        for (key, v, lo, hi) in [
            (
                "planner.actor_fraction",
                self.planner.actor_fraction,
                0.0,
                1.0,
            ),
            ("planner.momentum", self.planner.momentum, 0.0, 1.0),
            (
                "planner.mean_momentum",
                self.planner.mean_momentum,
                0.0,
                1.0,
            ),
            ("model.holdout_ratio", self.model.holdout_ratio, 0.0, 0.9),
            ("sac.gamma", self.sac.gamma, 0.0, 1.0),
            ("sac.tau", self.sac.tau, 0.0, 1.0),
        ] {
            if !(lo..=hi).contains(&v) {
                return bad(format!("{key} = {v} must lie in [{lo}, {hi}]"));
            }
        }
        if !(0.0..1.0).contains(&self.planner.action_smoothing) {
            return bad(format!(
                "planner.action_smoothing = {} must lie in [0, 1) (1 would ignore the new plan)",
                self.planner.action_smoothing
            ));
        }
        for (key, v) in [
            ("planner.temperature", self.planner.temperature),
            ("sac.actor_lr", self.sac.actor_lr),
            ("sac.critic_lr", self.sac.critic_lr),
            ("sac.alpha_lr", self.sac.alpha_lr),
            ("model.lr", self.model.lr),
            ("sac.updates_per_step", self.sac.updates_per_step),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{key} = {v} must be a positive number"));
            }
        }
        for (key, v) in [
            ("planner.beta_pess", self.planner.beta_pess),
            ("planner.actor_noise_std", self.planner.actor_noise_std),
            ("safe.cost_scale", self.safe.cost_scale),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{key} = {v} must be a non-negative number"));
            }
        }
        let ppo = &self.ppo_lag;
        for (key, v) in [
            ("ppo_lag.actor_lr", ppo.actor_lr),
            ("ppo_lag.critic_lr", ppo.critic_lr),
            ("ppo_lag.clip", ppo.clip),
            ("ppo_lag.max_grad_norm", ppo.max_grad_norm),
            ("ppo_lag.lambda_lr", ppo.lambda_lr),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{key} = {v} must be a positive number"));
            }
        }
        for (key, v) in [
            ("ppo_lag.target_kl", ppo.target_kl),
            ("ppo_lag.critic_l2", ppo.critic_l2),
            ("ppo_lag.entropy_coef", ppo.entropy_coef),
            ("ppo_lag.cost_limit", ppo.cost_limit),
            ("ppo_lag.lambda_init", ppo.lambda_init),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{key} = {v} must be a non-negative number"));
            }
        }
        for (key, v) in [
            ("ppo_lag.gamma", ppo.gamma),
            ("ppo_lag.gae_lambda", ppo.gae_lambda),
            ("ppo_lag.cost_gamma", ppo.cost_gamma),
            ("ppo_lag.cost_gae_lambda", ppo.cost_gae_lambda),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(format!("{key} = {v} must lie in [0, 1]"));
            }
        }
        if !ppo.init_log_std.is_finite() {
            return bad("ppo_lag.init_log_std must be a finite number".into());
        }
        if ppo.hidden.contains(&0) {
            return bad("hidden layer widths must be at least 1".into());
        }
        if self.sac.actor_hidden.contains(&0)
            || self.sac.critic_hidden.contains(&0)
            || self.model.hidden.contains(&0)
        {
            return bad("hidden layer widths must be at least 1".into());
        }
        Ok(())
    }

    /// The config as TOML text (the file written into every run directory).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("config serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_spec() {
        let c = Config::default();
        c.validate().unwrap();
        // Appendix Table 3 (online ARC).
        let p = &c.planner;
        assert_eq!(
            (p.horizon, p.population, p.particles, p.iterations),
            (3, 100, 4, 5)
        );
        assert_eq!(
            (p.actor_fraction, p.temperature, p.momentum),
            (0.05, 1.0, 0.1)
        );
        assert_eq!(p.kind, PlannerKind::Arc);
        assert_eq!(p.terminal_q, TerminalQ::Q1);
        assert!(p.discount && p.elites_only);
        assert_eq!(
            (p.shift_fill, p.train_action),
            (ShiftFill::Repeat, TrainAction::Sample)
        );
        assert_eq!((p.mean_momentum, p.beta_pess), (0.0, 0.0));
        // Table 2 and spec §2.3 (ensemble).
        let m = &c.model;
        assert_eq!((m.ensemble_size, m.elites, m.train_every), (7, 5, 250));
        assert_eq!(m.hidden, vec![200; 4]);
        assert_eq!((m.lr, m.batch_size), (1e-3, 256));
        assert_eq!(m.weight_decay, vec![2.5e-5, 5e-5, 7.5e-5, 7.5e-5, 1e-4]);
        assert_eq!((m.logvar_min, m.logvar_max), (-10.0, 0.5));
        assert_eq!((m.holdout_ratio, m.max_holdout, m.patience), (0.2, 5000, 5));
        assert!(m.restore_best && m.learn_reward);
        // Appendix C.2 (SAC).
        let s = &c.sac;
        assert_eq!((s.actor_lr, s.critic_lr, s.batch_size), (3e-4, 3e-4, 256));
        assert_eq!(
            (s.gamma, s.tau, s.buffer_size, s.start_steps),
            (0.99, 0.005, 1_000_000, 1000)
        );
        // The actor's log-std clamp [−20, 2] is loop-nn's (loop_nn::actor::LOG_STD_MIN/MAX).
        assert_eq!(
            (loop_nn::actor::LOG_STD_MIN, loop_nn::actor::LOG_STD_MAX),
            (-20.0, 2.0)
        );
        // Spec §2.7 (safeLOOP).
        assert_eq!((c.safe.cost_threshold, c.safe.min_safe), (0.2, 10));
        // Issue 20: Algorithm 4's output μ_T is executed in training, its cost counts the
        // current state, iterations are fixed; ensemble fits have no epoch cap ("till
        // convergence"); CEM keeps the authors' 20 elites; β_pess multiplies the appendix's
        // statistic; no action smoothing; deterministic actor candidates.
        let safe = &c.safe;
        assert_eq!(safe.train_action, TrainAction::Mean);
        assert!(safe.cost_includes_current_state && !safe.adaptive_iterations);
        assert_eq!(c.model.max_epochs, 0);
        assert_eq!(p.cem_elites, 20);
        assert_eq!(p.pessimism, Pessimism::MemberVariance);
        assert_eq!(p.action_smoothing, 0.0);
        assert_eq!(p.actor_candidates, ActorCandidates::Deterministic);
    }

    /// Issue 20 items 5, 6 and 10: the safety presets start with the authors' 10k agent steps of
    /// uniform actions (their start_timesteps counts action-repeat steps); PPO-Lagrangian's
    /// preset takes safeLOOP's asymptotic cost as its limit (appendix C.4) and the benchmark's 25
    /// is a preset of its own; the swimmer preset runs the authors' fixed swimmer.
    #[test]
    fn presets_follow_the_authors_and_the_appendix() {
        let build = |name: &str| ConfigBuilder::new().preset(name).unwrap().build().unwrap();
        for name in ["safety-pointgoal1", "safety-cargoal1", "safety-drift"] {
            assert_eq!(build(name).sac.start_steps, 10_000, "{name}");
        }
        let drift = build("safety-drift");
        assert_eq!(drift.env.id, "Drift-v0-loop");
        assert_eq!(drift.safe.cost_scale, 1.0);
        assert_eq!(build("safety-pointgoal1-ppo-lag").ppo_lag.cost_limit, 1.9);
        assert_eq!(
            build("safety-pointgoal1-ppo-lag-25").ppo_lag.cost_limit,
            25.0
        );
        assert_eq!(build("swimmer").env.id, "SwimmerFixed-v5");
        assert_eq!(build("pengoal").env.id, "PenGoal-v1");
        assert_eq!(build("claw").env.id, "Claw-v1");
    }

    #[test]
    fn every_preset_builds() {
        for (name, _, _) in PRESETS {
            let c = ConfigBuilder::new().preset(name).unwrap().build().unwrap();
            assert!(!c.env.id.is_empty(), "{name}");
        }
    }

    #[test]
    fn resolved_config_round_trips() {
        let c = ConfigBuilder::new()
            .preset("hopper")
            .unwrap()
            .set("planner.kind=cem")
            .unwrap()
            .set("model.hidden=[64, 64]")
            .unwrap()
            .set("model.weight_decay=[1e-4, 1e-4, 1e-4]")
            .unwrap()
            .build()
            .unwrap();
        assert_eq!(c.planner.kind, PlannerKind::Cem);
        let again = ConfigBuilder::new()
            .toml_str(&c.to_toml())
            .unwrap()
            .build()
            .unwrap();
        assert_eq!(again, c);
    }

    #[test]
    fn every_key_is_reachable_by_set() {
        // Each schema key accepts its own default through `--set`.
        let schema = schema();
        for path in key_paths() {
            let (section, key) = path.split_once('.').unwrap();
            let value = schema[section][key].clone();
            ConfigBuilder::new()
                .set(&format!("{path}={value}"))
                .unwrap_or_else(|e| panic!("{path}: {e}"))
                .build()
                .unwrap();
        }
    }

    #[test]
    fn list_elements_are_type_checked() {
        let err = ConfigBuilder::new()
            .set("model.hidden=[200, \"x\"]")
            .unwrap_err();
        assert!(err.to_string().contains("model.hidden"), "{err}");
    }

    #[test]
    fn table4_presets_set_arc_offline_with_eta_the_reciprocal() {
        assert_eq!(
            table4_preset("loop-crr", "Hopper-v5", "medium").as_deref(),
            Some("loop-crr/hopper-medium")
        );
        assert_eq!(table4_preset("loop-plas", "Pendulum-v1", "medium"), None);
        assert_eq!(table4_preset("crr", "Hopper-v5", "medium"), None);
        // Table 4, LOOP-CRR on hopper-medium: h 2, 1/η 3, β_pess 1, σ 0.01.
        let c = ConfigBuilder::new()
            .preset("loop-crr/hopper-medium")
            .unwrap()
            .build()
            .unwrap();
        let p = &c.planner;
        assert_eq!((p.actor_fraction, p.iterations, p.horizon), (1.0, 1, 2));
        assert!((p.temperature - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!((p.beta_pess, p.actor_noise_std), (1.0, 0.01));
        assert_eq!(table4_presets().len(), TABLE4.len() + 1);
        for (name, _, _) in table4_presets() {
            ConfigBuilder::new().preset(&name).unwrap().build().unwrap();
        }
    }

    /// Every float key (scalars and lists) of the schema.
    fn float_keys() -> Vec<(String, bool)> {
        let mut out = Vec::new();
        for (section, table) in schema() {
            for (key, value) in table.as_table().unwrap() {
                match value {
                    toml::Value::Float(_) => out.push((format!("{section}.{key}"), false)),
                    toml::Value::Array(a) if matches!(a.first(), Some(toml::Value::Float(_))) => {
                        out.push((format!("{section}.{key}"), true))
                    }
                    _ => {}
                }
            }
        }
        out
    }

    #[test]
    fn every_float_key_has_a_bound_and_rejects_non_finite_values() {
        let keys = float_keys();
        assert!(keys.len() > 40, "{keys:?}");
        for (key, list) in &keys {
            let &(_, lo, hi, open) = FLOAT_BOUNDS
                .iter()
                .find(|(k, ..)| k == key)
                .unwrap_or_else(|| panic!("{key} has no entry in FLOAT_BOUNDS"));
            assert!(lo < hi, "{key}");
            let set = |v: &str| {
                let v = if *list {
                    let n = schema()[key.split_once('.').unwrap().0]
                        [key.split_once('.').unwrap().1]
                        .as_array()
                        .unwrap()
                        .len();
                    format!("[{}]", vec![v; n].join(", "))
                } else {
                    v.to_string()
                };
                ConfigBuilder::new()
                    .set(&format!("{key}={v}"))
                    .unwrap()
                    .build()
            };
            for bad in ["nan", "inf", "-inf"] {
                let err = set(bad).unwrap_err().to_string();
                assert!(
                    err.contains(key.as_str()) && err.contains("finite"),
                    "{err}"
                );
            }
            // Just outside the range on either side.
            let above = format!("{:?}", hi + hi.abs().max(1.0));
            let err = set(&above).unwrap_err().to_string();
            assert!(
                err.contains(key.as_str()) && err.contains("out of range"),
                "{err}"
            );
            let below = if open { lo } else { lo - lo.abs().max(1.0) };
            let err = set(&format!("{below:?}")).unwrap_err().to_string();
            assert!(
                err.contains(key.as_str()) && err.contains("out of range"),
                "{err}"
            );
        }
        for (key, ..) in FLOAT_BOUNDS {
            assert!(
                keys.iter().any(|(k, _)| k == key),
                "{key} is not a float key"
            );
        }
    }

    #[test]
    fn the_issues_values_are_rejected() {
        for assignment in [
            "sac.init_log_alpha=nan",
            "sac.init_log_alpha=1000",
            "sac.target_entropy_scale=nan",
            "safe.cost_threshold=nan",
        ] {
            let key = assignment.split('=').next().unwrap();
            let err = ConfigBuilder::new()
                .set(assignment)
                .unwrap()
                .build()
                .unwrap_err()
                .to_string();
            assert!(err.contains(key), "{assignment}: {err}");
        }
    }

    #[test]
    fn sizes_are_bounded_and_integers_non_negative() {
        for (key, max) in SIZE_BOUNDS {
            let (section, name) = key.split_once('.').unwrap();
            let default = &schema()[section][name];
            let too_big = match default {
                toml::Value::Array(_) => format!("[{}]", max + 1),
                _ => (max + 1).to_string(),
            };
            let err = ConfigBuilder::new()
                .set(&format!("{key}={too_big}"))
                .unwrap_or_else(|e| panic!("{key}: {e}"))
                .build()
                .unwrap_err()
                .to_string();
            assert!(err.contains(key) && err.contains("sane bound"), "{err}");
        }
        for path in key_paths() {
            let (section, name) = path.split_once('.').unwrap();
            let negative = match &schema()[section][name] {
                toml::Value::Integer(_) => "-1",
                toml::Value::Array(a) if matches!(a.first(), Some(toml::Value::Integer(_))) => {
                    "[-1]"
                }
                _ => continue,
            };
            let err = ConfigBuilder::new()
                .set(&format!("{path}={negative}"))
                .unwrap_err()
                .to_string();
            assert!(
                err.contains(&path) && err.contains("non-negative integer"),
                "{err}"
            );
        }
        // More layers than any network has.
        let err = ConfigBuilder::new()
            .set(&format!("sac.actor_hidden=[{}]", vec!["8"; 65].join(", ")))
            .unwrap()
            .build()
            .unwrap_err()
            .to_string();
        assert!(err.contains("sac.actor_hidden has 65 entries"), "{err}");
    }

    #[test]
    fn an_online_algorithm_with_a_dataset_is_a_conflict() {
        let err = ConfigBuilder::new()
            .set("run.algo=sac")
            .unwrap()
            .set("offline.dataset=x.hdf5")
            .unwrap()
            .build()
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("learns online") && err.contains("x.hdf5"),
            "{err}"
        );
    }

    #[test]
    fn plas_needs_policy_steps_after_its_vae() {
        let err = ConfigBuilder::new()
            .set("run.algo=plas")
            .unwrap()
            .set("offline.dataset=x.hdf5")
            .unwrap()
            .set("run.steps=1000")
            .unwrap()
            .build()
            .unwrap_err();
        assert!(err.to_string().contains("plas.vae_steps = 500000"), "{err}");
    }
}
