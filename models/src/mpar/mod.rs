//! mpar: to be written.
