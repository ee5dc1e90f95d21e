//! Learning side of quama-dose: demonstration records and, later, the networks (skill policy,
//! delta Quantity Prediction Model). Knows tensors and records, nothing of robots.
