//! The controllers a run can name ([`ControllerSpec`]): `run --controller NAME` and the
//! `controller` of a run's recorded parameters, which a resume reads back.
//!
//! Adding a controller is one entry in the `registry!` list below: its doc line (the help
//! text), its variant, its name, and how to build it from a [`ControllerSetup`].

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::bc::BcController;
use super::learned::PolicyVariant;
use super::pd::PdController;
use super::quama::QuamaController;
use super::teleop::TeleopController;
use super::{ControlError, Controller};

/// What a controller may be built from: the run's settings that are not about the pour.
#[derive(Debug, Clone, Default, PartialEq)]
#[non_exhaustive]
pub struct ControllerSetup {
    /// The run's seed (a stochastic policy seeds its sampling from it, so a run repeats).
    pub seed: u64,
    /// Where learned controllers load their weights from; `None` for the repository's
    /// `models/weights` ([`super::learned::default_weights_dir`]).
    pub weights_dir: Option<PathBuf>,
}

impl ControllerSetup {
    pub fn new(seed: u64) -> Self {
        ControllerSetup { seed, weights_dir: None }
    }

    /// The same setup with learned weights from `dir`.
    pub fn with_weights_dir(mut self, dir: Option<PathBuf>) -> Self {
        self.weights_dir = dir;
        self
    }

    /// The weights folder learned controllers use.
    pub fn weights_dir(&self) -> PathBuf {
        self.weights_dir.clone().unwrap_or_else(super::learned::default_weights_dir)
    }
}

/// Why a controller name is not one of the registry's.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown controller '{name}' (known: {known})")]
pub struct UnknownController {
    pub name: String,
    pub known: String,
}

macro_rules! registry {
    ($($(#[doc = $doc:literal])+ $variant:ident = $name:literal => $build:expr;)+) => {
        /// A controller by name; serialises as its name (`"pd"`).
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
        pub enum ControllerSpec {
            $($(#[doc = $doc])+ #[serde(rename = $name)] $variant,)+
        }

        impl ControllerSpec {
            /// Every registered controller, in registry order.
            pub const ALL: &'static [ControllerSpec] = &[$(ControllerSpec::$variant),+];

            /// The name `--controller` takes and the audit trail records.
            pub fn name(self) -> &'static str {
                match self {
                    $(ControllerSpec::$variant => $name,)+
                }
            }

            /// One line of help.
            pub fn help(self) -> &'static str {
                match self {
                    $(ControllerSpec::$variant => concat!($($doc),+).trim_ascii(),)+
                }
            }

            /// A fresh controller of this kind.
            pub fn build(self, setup: &ControllerSetup) -> Result<Box<dyn Controller>, ControlError> {
                let build: fn(&ControllerSetup) -> Result<Box<dyn Controller>, ControlError> =
                    match self {
                        $(ControllerSpec::$variant => $build,)+
                    };
                build(setup)
            }
        }
    };
}

registry! {
    /// QuaMa, `run`'s default: the skill policy refined every tick by the delta QPM through
    /// MPAR (weights of --weights).
    Quama = "quama" => |setup| Ok(Box::new(QuamaController::load(
        &setup.weights_dir(),
        setup.seed,
    )?));
    /// The paper's PD baseline: tilt only, stops when the reading reaches the target.
    Pd = "pd" => |_| Ok(Box::new(PdController::default()));
    /// A scripted demonstrator pouring like a careful person (seeded by --seed).
    Teleop = "teleop" => |setup| Ok(Box::new(TeleopController::new(setup.seed)));
    /// The skill policy alone (the paper's BC baseline), with the weights of --weights.
    Bc = "bc" => |setup| Ok(Box::new(BcController::load(
        &setup.weights_dir(),
        PolicyVariant::Weighted,
        setup.seed,
    )?));
}

impl std::str::FromStr for ControllerSpec {
    type Err = UnknownController;

    fn from_str(name: &str) -> Result<Self, Self::Err> {
        ControllerSpec::ALL.iter().copied().find(|c| c.name() == name).ok_or_else(|| {
            let known: Vec<&str> = ControllerSpec::ALL.iter().map(|c| c.name()).collect();
            UnknownController { name: name.to_string(), known: known.join(", ") }
        })
    }
}

impl std::fmt::Display for ControllerSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_build_the_controller_they_name() {
        for spec in ControllerSpec::ALL {
            assert_eq!(spec.name().parse::<ControllerSpec>(), Ok(*spec));
            let json = serde_json::to_value(spec).unwrap();
            assert_eq!(json, serde_json::json!(spec.name()), "recorded as its name");
            assert_eq!(serde_json::from_value::<ControllerSpec>(json).unwrap(), *spec);
            let controller = spec.build(&ControllerSetup::new(1)).unwrap();
            assert_eq!(controller.name(), spec.name());
            assert_eq!(controller.provenance().name, spec.name());
            assert!(!spec.help().is_empty());
        }
        let unknown = "mpc".parse::<ControllerSpec>().unwrap_err();
        assert_eq!(unknown.to_string(), "unknown controller 'mpc' (known: quama, pd, teleop, bc)");
    }
}
