//! What a run leaves behind: the audit trail and its writer, the HTML report, the paper's
//! metrics and demonstration episodes.

pub mod audit;
pub mod demo_noise;
pub mod demo_record;
pub mod metrics;
pub mod plot;
pub mod report;
pub mod run_audit;
