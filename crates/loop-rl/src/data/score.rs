//! Normalised scores: `100 · (return − random) / (expert − random)`, D4RL's convention.

use serde::Serialize;

/// The returns that map to scores 0 and 100, and where they come from.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReferenceScores {
    pub min: f64,
    pub max: f64,
    pub source: String,
}

/// `100 · (ret − min) / (max − min)`.
pub fn normalised_score(ret: f64, refs: &ReferenceScores) -> f64 {
    100.0 * (ret - refs.min) / (refs.max - refs.min)
}

/// D4RL's reference returns (`d4rl/infos.py`, REF_MIN_SCORE / REF_MAX_SCORE, the same for every
/// dataset of a task): a random policy's and an expert's return on the gym `-v2` tasks.
const D4RL_REFERENCES: [(&str, f64, f64); 4] = [
    ("halfcheetah", -280.178953, 12135.0),
    ("hopper", -20.272305, 3234.3),
    ("walker2d", 1.629008, 4592.3),
    ("ant", -325.6, 3879.7),
];

/// D4RL's reference scores for a task id such as `HalfCheetah-v5` or `hopper-medium-v2`.
pub fn d4rl_reference(env_id: &str) -> Option<ReferenceScores> {
    let id = env_id.to_ascii_lowercase();
    let family = id.split(['-', '_', '/']).next().unwrap_or_default();
    D4RL_REFERENCES
        .iter()
        .find(|(name, _, _)| family == *name)
        .map(|&(name, min, max)| ReferenceScores {
            min,
            max,
            source: format!("D4RL's constants for {name} (measured on the -v2 task)"),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn d4rl_constants_by_task_family() {
        let r = d4rl_reference("HalfCheetah-v5").unwrap();
        assert_eq!((r.min, r.max), (-280.178953, 12135.0));
        assert_eq!(normalised_score(r.min, &r), 0.0);
        assert!((normalised_score(r.max, &r) - 100.0).abs() < 1e-12);
        assert_eq!(d4rl_reference("hopper-medium-v2").unwrap().max, 3234.3);
        assert_eq!(d4rl_reference("Walker2d-v5").unwrap().min, 1.629008);
        assert_eq!(d4rl_reference("Ant-v5").unwrap().max, 3879.7);
        // Not a D4RL locomotion task (and not a prefix match: "antmaze" is no "ant").
        assert!(d4rl_reference("Pendulum-v1").is_none());
        assert!(d4rl_reference("antmaze-umaze-v2").is_none());
    }
}
