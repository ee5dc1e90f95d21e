//! qpm: to be written.
