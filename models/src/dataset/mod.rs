//! dataset: to be written.
