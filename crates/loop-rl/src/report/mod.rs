//! What a run writes for people: metrics files (CSV + JSONL).

pub mod metrics;

pub use metrics::{MetricsWriter, Row};
