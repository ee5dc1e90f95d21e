//! UFACTORY xArm over the controller's own TCP protocol (command channel and report stream).
pub mod backend;
pub mod codes;
pub mod controller;
pub mod frame;
pub mod params;
pub mod report;
