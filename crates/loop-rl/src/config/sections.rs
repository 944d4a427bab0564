//! The config's sections: one typed struct per `[section]`, with the spec's defaults, and the
//! enums of their string choices.

use serde::{Deserialize, Serialize};

use super::Algo;

/// The run's schedule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Algorithm: `loop-sac` (Algorithm 1: ARC acts, SAC learns the value), `sac`, `sac-evalloop`
    /// (SAC trains alone, ARC only evaluates), `pets` (CEM over H model rewards, no value),
    /// `safeloop` (LOOP-SAC with safeARC), `ppo-lag` (PPO-Lagrangian, on-policy), `cpo` and `lbpo`
    /// (the trust-region safe baselines), `loop-sarsa`
    /// (LOOP with a SARSA terminal Q), `loop-mopo` (LOOP on MOPO's SAC, online), `sac-ve` (SAC with a model value expansion), `mbpo`
    /// (SAC on model rollouts), `polo` (modified POLO: MPPI with a learned state value), `random` (a
    /// uniform-random policy through the same loop and evaluation); offline, from
    /// `offline.dataset`: `crr`, `plas`, `loop-crr`, `loop-plas`, `mopo`.
    pub algo: Algo,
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
    /// Also write every metrics row into TensorBoard event files in the run directory (tags under
    /// `eval/`, `train/`, `model/`, `plan/`): `tensorboard --logdir runs`.
    pub tensorboard: bool,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            algo: Algo::Random,
            label: String::new(),
            seed: 0,
            steps: 10_000,
            eval_every: 1_000,
            eval_episodes: 5,
            checkpoint_every: 5_000,
            threads: 2,
            log_every_s: 10.0,
            policy_snapshots: false,
            tensorboard: true,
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
    pub next_obs: NextObs,
    /// LOOP offline (`loop-crr`, `loop-plas`): a model directory written by `loop-rl model fit`
    /// to plan with. Empty: the run fits the ensemble on the dataset before its first gradient
    /// step (Algorithm 2; the `model` section, to convergence by its early stopping).
    pub model: String,
}

impl Default for OfflineConfig {
    fn default() -> Self {
        Self {
            dataset: String::new(),
            next_obs: NextObs::Auto,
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
    pub weight: CrrWeight,
    /// β of the exponential weights.
    pub beta: f64,
    /// Cap of the exponential weights.
    pub max_weight: f64,
    /// m: policy samples whose mean Q is the baseline of the advantage A(s, a) = Q(s, a) − mean Q(s, a').
    pub action_samples: usize,
    /// Online LOOP-CRR (`--algo loop-crr` without a dataset): gradient steps per environment step
    /// (appendix D.7: 20).
    pub updates_per_step: f64,
    /// Online LOOP-CRR: uniform-random steps before the policy acts and learns.
    pub start_steps: usize,
    /// Online LOOP-CRR: the replay buffer's capacity.
    pub buffer_size: usize,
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
            weight: CrrWeight::Exp,
            beta: 1.0,
            max_weight: 20.0,
            action_samples: 4,
            updates_per_step: 20.0,
            start_steps: 1000,
            buffer_size: 1_000_000,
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
    /// Hidden widths.
    pub hidden: Vec<usize>,
    /// The hidden layers' activation: `silu` (Swish, the spec's and the authors' code's) or
    /// `relu` (appendix D.7's model for LOOP-MOPO and online LOOP-CRR).
    pub activation: ModelActivation,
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
            activation: ModelActivation::Silu,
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

/// The dynamics ensemble's hidden activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelActivation {
    /// SiLU (Swish): x·σ(x).
    Silu,
    /// max(0, x).
    Relu,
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

/// CPO (`--algo cpo`), the trust-region constrained baseline. Defaults are the safety
/// benchmark's that the LOOP paper ran (Ray et al. 2019: safety-starter-agents' `cpo` under its
/// `scripts/experiment.py`): policy and critics [256, 256] tanh, a state-independent log-std
/// starting at −0.5, 30000 steps per epoch, KL radius 0.01, 10 conjugate-gradient steps with
/// damping 0.1, a line search of 10 steps shrinking by 0.8, 80 full-batch critic steps of Adam
/// 1e-3, GAE λ 0.97, cost limit 25 per episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CpoConfig {
    /// Hidden widths of the policy mean and of both critics (tanh).
    pub hidden: Vec<usize>,
    /// Initial log-std of the Gaussian policy (learned, state-independent).
    pub init_log_std: f64,
    /// Environment steps collected per update.
    pub steps_per_epoch: usize,
    /// δ: the trust region's radius in mean KL(old ‖ new).
    pub target_kl: f64,
    /// Conjugate-gradient steps for H⁻¹g and H⁻¹b.
    pub cg_iters: usize,
    /// Added to the Fisher matrix's diagonal.
    pub damping: f64,
    /// The line search shrinks the step by this factor ...
    pub backtrack_coeff: f64,
    /// ... at most this many times (then the policy stays).
    pub backtrack_iters: usize,
    /// Adam learning rate of the reward and cost critics.
    pub critic_lr: f64,
    /// Passes of the critics over the epoch per update.
    pub critic_iters: usize,
    /// Minibatch of the critics' passes (at most the epoch: the default is the whole epoch).
    pub critic_batch_size: usize,
    /// γ and GAE λ of the reward.
    pub gamma: f64,
    pub gae_lambda: f64,
    /// γ and GAE λ of the cost.
    pub cost_gamma: f64,
    pub cost_gae_lambda: f64,
    /// Standardise reward advantages and centre cost advantages per epoch.
    pub standardize_advantages: bool,
    /// Normalise observations by their running mean and std (the benchmark does not).
    pub obs_normalize: bool,
    /// d: the episode cost the constraint keeps below.
    pub cost_limit: f64,
    /// Divide c = J_c − d by the mean episode length, as the benchmark does (bᵀx is a per-step
    /// surrogate); false: OmniSafe's CPO, which uses J_c − d as it is.
    pub rescale_by_episode_length: bool,
    /// The sign convention of r in the closed-form dual: the paper's (and the benchmark code's),
    /// or OmniSafe's, which uses the paper's formulas with the opposite sign of r.
    pub dual: CpoDual,
}

impl Default for CpoConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256],
            init_log_std: -0.5,
            steps_per_epoch: 30_000,
            target_kl: 0.01,
            cg_iters: 10,
            damping: 0.1,
            backtrack_coeff: 0.8,
            backtrack_iters: 10,
            critic_lr: 1e-3,
            critic_iters: 80,
            critic_batch_size: 30_000,
            gamma: 0.99,
            gae_lambda: 0.97,
            cost_gamma: 0.99,
            cost_gae_lambda: 0.97,
            standardize_advantages: true,
            obs_normalize: false,
            cost_limit: 25.0,
            rescale_by_episode_length: true,
            dual: CpoDual::Paper,
        }
    }
}

/// The sign convention of r in CPO's dual ([`CpoConfig::dual`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CpoDual {
    /// Achiam et al.'s appendix 10.2, which minimises the loss: r = g_lossᵀH⁻¹b (so does
    /// safety-starter-agents' `CPOAgent`).
    Paper,
    /// OmniSafe's `CPO`: the same formulas with r = gᵀH⁻¹b of the reward's ascent gradient g,
    /// the opposite sign. Its step can leave the linearised constraint violated when the
    /// constraint is active (a unit test shows one).
    Omnisafe,
}

/// LBPO (`--algo lbpo`), the LOOP authors' log-barrier constrained baseline. Defaults are their
/// code's (hari-sikchi/LBPO, `LBPO.py` and its command line): a deterministic actor [256, 256]
/// ReLU with fixed action noise 0.05, critics Q_r(s, a), Q_c(s, a) [256, 256] tanh fitted by 80
/// full-batch steps of Adam 1e-3 on discounted returns, 30000 steps per epoch, γ 0.99, barrier
/// β 0.01 used once β/ε exceeds 0.05, a KL radius of 0.012 (10 conjugate-gradient steps, damping
/// 0.1, 10 halvings accepting at 10 % of the predicted improvement), 10 halvings of the mix
/// towards the baseline policy, cost limit 25 per episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LbpoConfig {
    /// Hidden widths of the deterministic actor (ReLU; tanh into the action box).
    pub actor_hidden: Vec<usize>,
    /// Hidden widths of Q_r and Q_c (tanh).
    pub critic_hidden: Vec<usize>,
    /// Standard deviation of the Gaussian noise added to the actor's action in training.
    pub action_noise: f64,
    /// Environment steps collected per update.
    pub steps_per_epoch: usize,
    /// γ of the reward and cost returns, and of ε = (1 − γ)(d − J_c).
    pub gamma: f64,
    /// β of the log barrier β log(ε − ΔQ_c).
    pub beta: f64,
    /// The barrier enters the policy loss once its gradient weight β/ε exceeds this.
    pub beta_threshold: f64,
    /// The trust region's radius: mean KL between the fixed-noise Gaussians of the old and new
    /// actor (the authors' `target_l2`).
    pub max_kl: f64,
    /// Conjugate-gradient steps of the natural gradient.
    pub cg_iters: usize,
    /// Added to the Fisher matrix's diagonal.
    pub damping: f64,
    /// Halvings of the trust-region step before keeping the policy.
    pub backtrack_iters: usize,
    /// A step is accepted once the loss falls by more than this share of its linear prediction.
    pub accept_ratio: f64,
    /// Halvings of the mix towards the baseline policy.
    pub mix_steps: usize,
    /// Adam learning rate of the critics.
    pub critic_lr: f64,
    /// Passes of the critics over the epoch per update.
    pub critic_iters: usize,
    /// Minibatch of the critics' passes (at most the epoch: the default is the whole epoch).
    pub critic_batch_size: usize,
    /// d: the episode cost the barrier keeps below.
    pub cost_limit: f64,
}

impl Default for LbpoConfig {
    fn default() -> Self {
        Self {
            actor_hidden: vec![256, 256],
            critic_hidden: vec![256, 256],
            action_noise: 0.05,
            steps_per_epoch: 30_000,
            gamma: 0.99,
            beta: 0.01,
            beta_threshold: 0.05,
            max_kl: 0.012,
            cg_iters: 10,
            damping: 0.1,
            backtrack_iters: 10,
            accept_ratio: 0.1,
            mix_steps: 10,
            critic_lr: 1e-3,
            critic_iters: 80,
            critic_batch_size: 30_000,
            cost_limit: 25.0,
        }
    }
}

/// CRR's weight of an advantage A.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CrrWeight {
    /// min(exp(A/β), max_weight).
    Exp,
    /// 1[A > 0].
    Binary,
}

/// Which next observation a Q-learning transition of a dataset takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NextObs {
    /// The file's `next_observations` when it has them, else `observations[i + 1]`. The two
    /// agree everywhere except at terminal rows, where `observations[i + 1]` is already the next
    /// episode's first observation (a transition no dynamics model should learn).
    #[default]
    Auto,
    /// Always `observations[i + 1]`: D4RL's `qlearning_dataset` bit for bit.
    Shifted,
}

/// SAC-VE (`--algo sac-ve`): SAC whose critic target is an H-step model-based value expansion
/// (Feinberg et al. 2018, MVE; the paper's appendix C.2 runs it on SAC as MBPO's codebase does),
/// through the same dynamics ensemble (section `model`, retrained every `model.train_every`
/// steps) as LOOP.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SacVeConfig {
    /// H: imagined steps from each sampled transition's next state (3, as LOOP's horizon). The
    /// critic regresses on the H + 1 states of the expansion (MVE's TD-k), each towards its own
    /// tail of the expansion; 0 is SAC's one-step target.
    pub horizon: usize,
}

impl Default for SacVeConfig {
    fn default() -> Self {
        Self { horizon: 3 }
    }
}

/// MBPO (`--algo mbpo`; Janner et al. 2019, the settings of its authors' code, `mbpo/` configs):
/// every `model.train_every` steps the ensemble retrains on the whole buffer and
/// `rollout_batch_size` rollouts of the current rollout length start from replay states into a
/// model buffer; SAC trains `updates_per_step` times per environment step on minibatches that
/// are `real_ratio` real and the rest model rows. Per-task settings: the `mbpo-*` presets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MbpoConfig {
    /// Rollouts started at each model retraining (MBPO: 100k).
    pub rollout_batch_size: usize,
    /// Share of each SAC minibatch drawn from real transitions (MBPO: 0.05); the rest from the
    /// model buffer.
    pub real_ratio: f64,
    /// `[min_epoch, max_epoch, min_length, max_length]`: the rollout length is `min_length` up
    /// to epoch `min_epoch`, then grows linearly to `max_length` at `max_epoch` (truncated to an
    /// integer), an epoch being `epoch_length` steps after the random warm-up. MBPO's default
    /// `[20, 100, 1, 1]`; HalfCheetah `[20, 150, 1, 1]`, Hopper `[20, 150, 1, 15]`.
    pub rollout_schedule: Vec<usize>,
    /// Environment steps per MBPO epoch (1000; InvertedPendulum 250).
    pub epoch_length: usize,
    /// Epochs of model rollouts the model buffer keeps (MBPO: 1; Humanoid 5): its capacity is
    /// `retain_epochs × length × rollout_batch_size × epoch_length / model.train_every`.
    pub retain_epochs: usize,
    /// G: SAC gradient steps per environment step (MBPO's `n_train_repeat`: 20; HalfCheetah 40,
    /// InvertedPendulum 10). MBPO's SAC takes this instead of `sac.updates_per_step`.
    pub updates_per_step: usize,
    /// Uniform-random steps before the first model training (MBPO: 5000; InvertedPendulum
    /// 500). MBPO's SAC takes this instead of `sac.start_steps`.
    pub start_steps: usize,
}

impl Default for MbpoConfig {
    fn default() -> Self {
        Self {
            rollout_batch_size: 100_000,
            real_ratio: 0.05,
            rollout_schedule: vec![20, 100, 1, 1],
            epoch_length: 1000,
            retain_epochs: 1,
            updates_per_step: 20,
            start_steps: 5000,
        }
    }
}

impl MbpoConfig {
    /// The rollout length at MBPO epoch `epoch` (see `rollout_schedule`).
    pub fn rollout_length(&self, epoch: usize) -> usize {
        let [min_epoch, max_epoch, min_len, max_len] = [
            self.rollout_schedule[0],
            self.rollout_schedule[1],
            self.rollout_schedule[2],
            self.rollout_schedule[3],
        ];
        if epoch <= min_epoch {
            return min_len;
        }
        let dx = ((epoch - min_epoch) as f64 / (max_epoch - min_epoch) as f64).min(1.0);
        (dx * (max_len as f64 - min_len as f64) + min_len as f64) as usize
    }

    /// The model buffer's capacity for rollouts of `length` steps, retraining every
    /// `train_every` steps.
    pub fn model_buffer_size(&self, length: usize, train_every: usize) -> usize {
        let rollouts_per_epoch =
            self.rollout_batch_size as f64 * self.epoch_length as f64 / train_every as f64;
        ((self.retain_epochs * length) as f64 * rollouts_per_epoch) as usize
    }
}

/// Modified POLO (`--algo polo`; Lowrey et al. 2019 as the paper's appendix D.2 runs it): MPPI
/// over H imagined rewards plus γ^H V(s_{H+1}) through the same dynamics ensemble as LOOP (section
/// `model`), with LOOP's planner settings (section `planner`; `kind = arc` is read as MPPI, which
/// POLO uses, and no actor candidates), discount `sac.gamma` and uniform warm-up `sac.start_steps`.
/// The state value V is learned by regression on trajectory-optimised targets: every
/// `update_every` steps, `value_updates` times, `value_batch` states are drawn IID from the replay
/// buffer and planned from (cold, no warm start) with the current V; each state's target is the
/// planner's softmax-weighted H-step return of its last iteration, and one Adam step fits V to
/// them. That planning per state is what makes POLO costly: `value_batch × value_updates /
/// update_every` extra planning calls per environment step. `target_tau < 1` makes the target
/// plans bootstrap with a polyak-averaged copy of V instead of V itself (LOOP's critic's device,
/// which neither POLO nor appendix D.2 describes; off by default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PoloConfig {
    /// States drawn from the replay buffer, and planned from, per value gradient step.
    pub value_batch: usize,
    /// Environment steps between value-update rounds.
    pub update_every: usize,
    /// Gradient steps (each with freshly planned targets) per round.
    pub value_updates: usize,
    /// Hidden widths of the value MLP (ReLU), LOOP's critic's by default.
    pub value_hidden: Vec<usize>,
    /// Adam learning rate of the value MLP, LOOP's critic's by default.
    pub value_lr: f64,
    /// τ of the target copy of V that the value targets' plans bootstrap with, moved
    /// `target ← (1 − τ) target + τ V` after each value step. 1 (the default) keeps no copy:
    /// the targets bootstrap with V itself, as POLO does; LOOP's critic uses 0.005.
    pub target_tau: f64,
}

impl Default for PoloConfig {
    fn default() -> Self {
        Self {
            value_batch: 32,
            update_every: 4,
            value_updates: 1,
            value_hidden: vec![256, 256],
            value_lr: 3e-4,
            target_tau: 1.0,
        }
    }
}

/// MOPO (`--algo mopo --dataset FILE`; Yu et al. 2020, the settings of its authors' code,
/// `examples/config/d4rl/`): the ensemble (section `model`, learning the reward) fitted once on
/// the dataset, then SAC (section `sac`) trained one gradient step at a time on minibatches that
/// are `real_ratio` dataset rows and the rest model rows. Every `rollout_every` gradient steps
/// (their step 0 included) `rollout_batch_size` rollouts of `rollout_length` steps start from
/// dataset states: SAC's stochastic actor acts, a uniformly random elite per row predicts, and
/// the reward stored is r − `penalty` · u(s, a), u the largest (over all members) norm of the
/// predicted standard deviation of [Δs, r]. The model buffer keeps `retain_epochs` rounds. Per
/// dataset settings (h, λ): the `mopo/<task>-<kind>` presets, chosen from the dataset's name.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MopoConfig {
    /// h: model steps per rollout (MOPO's D4RL settings: 1 or 5).
    pub rollout_length: usize,
    /// λ: the weight of the uncertainty penalty on model rewards (MOPO's D4RL settings: 0.5 to 5).
    pub penalty: f64,
    /// Rollouts started per round (MOPO: 50k).
    pub rollout_batch_size: usize,
    /// Gradient steps between rollout rounds (MOPO's `model_train_freq`, its epoch: 1000).
    pub rollout_every: usize,
    /// Rollout rounds the model buffer keeps (MOPO's `model_retain_epochs`: 5): its capacity is
    /// `retain_epochs × rollout_length × rollout_batch_size`.
    pub retain_epochs: usize,
    /// Share of each SAC minibatch drawn from the dataset (MOPO: 0.05); the rest from the model
    /// buffer.
    pub real_ratio: f64,
}

impl Default for MopoConfig {
    fn default() -> Self {
        Self {
            rollout_length: 5,
            penalty: 1.0,
            rollout_batch_size: 50_000,
            rollout_every: 1000,
            retain_epochs: 5,
            real_ratio: 0.05,
        }
    }
}

impl MopoConfig {
    /// The model buffer's capacity.
    pub fn model_buffer_size(&self) -> usize {
        self.retain_epochs
            .saturating_mul(self.rollout_length)
            .saturating_mul(self.rollout_batch_size)
    }
}
