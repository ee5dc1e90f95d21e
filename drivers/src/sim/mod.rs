//! The pouring simulator: the built-in station (see DESIGN.md section 5).
