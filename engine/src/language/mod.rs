//! The recipe language, from file to plan: reading YAML with positions, recipes, profiles,
//! station files, resolving them into a [`plan::Plan`], and `validate`.

pub mod budget;
pub mod diagnostic;
pub mod plan;
pub mod profile;
pub mod recipe;
pub mod station_file;
pub mod validate;
pub mod yaml;
