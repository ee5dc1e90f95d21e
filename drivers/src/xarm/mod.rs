//! UFACTORY xArm over the controller's own TCP protocol (command channel and report stream).
