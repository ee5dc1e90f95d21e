//! The shipped profile library and default station, compiled into the binary so that `run`
//! and `validate` work from any directory of a fresh clone. A test checks that these lists
//! name every file in `recipes/materials`, `recipes/containers` and `recipes/stations`.

macro_rules! embed {
    ($dir:literal: $($file:literal),* $(,)?) => {
        &[$((concat!("recipes/", $dir, "/", $file), include_str!(concat!("../../../../recipes/", $dir, "/", $file)))),*]
    };
}

/// (path relative to the repository, text) of each shipped material profile.
pub(crate) const MATERIALS: &[(&str, &str)] = embed!("materials":
    "water.yaml", "beer.yaml", "milk.yaml", "glycerol.yaml", "oil.yaml", "honey.yaml",
    "dark-soy-sauce.yaml", "coix.yaml", "red-beans.yaml", "green-beans.yaml",
    "chocolate-candy.yaml", "peanuts.yaml", "almonds.yaml", "broad-beans.yaml",
);

/// (path, text) of each shipped container profile.
pub(crate) const CONTAINERS: &[(&str, &str)] = embed!("containers":
    "a.yaml", "b.yaml", "c.yaml", "d.yaml", "e.yaml", "f.yaml", "beaker-600.yaml",
);

/// (path, text) of each shipped station file.
pub(crate) const STATIONS: &[(&str, &str)] =
    embed!("stations": "sim-default.yaml", "lab-bench.yaml", "wire.yaml");

/// The station `run` uses without `--station`.
pub(crate) const DEFAULT_STATION: (&str, &str) = STATIONS[0];
