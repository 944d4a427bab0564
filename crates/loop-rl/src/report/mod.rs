//! What a run writes for people: metrics files (CSV + JSONL) and learning-curve plots.

pub mod metrics;
pub mod plot;

pub use metrics::{MetricsWriter, Row};
