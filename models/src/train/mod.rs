//! train: to be written.
