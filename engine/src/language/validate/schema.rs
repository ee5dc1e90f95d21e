//! JSON Schemas of the four file kinds, generated from the Rust types with schemars and
//! checked in under `schemas/` (`quama-dose schema` writes them; a test fails when they are
//! stale). Editors pick them up from the `# yaml-language-server: $schema=...` first line.

use crate::language::profile::{ContainerProfile, MaterialFile};
use crate::language::recipe::schema::RecipeDoc;
use crate::language::station_file::StationFile;

/// `(file name, schema as pretty JSON with a final newline)` for each file kind.
pub fn all_schemas() -> Vec<(&'static str, String)> {
    let render = |s: schemars::Schema| {
        let mut text = serde_json::to_string_pretty(&s).unwrap_or_default();
        text.push('\n');
        text
    };
    vec![
        ("recipe.schema.json", render(schemars::schema_for!(RecipeDoc))),
        ("material.schema.json", render(schemars::schema_for!(MaterialFile))),
        ("container.schema.json", render(schemars::schema_for!(ContainerProfile))),
        ("station.schema.json", render(schemars::schema_for!(StationFile))),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::language::recipe::{PARAMETER_FIELDS, POUR_FIELDS, RECIPE_FIELDS, SOURCE_FIELDS};

    fn properties(schema: &serde_json::Value, def: Option<&str>) -> Vec<String> {
        let obj = match def {
            Some(d) => &schema["$defs"][d],
            None => schema,
        };
        let mut keys: Vec<String> =
            obj["properties"].as_object().unwrap().keys().cloned().collect();
        keys.sort();
        keys
    }

    fn sorted(fields: &[&str]) -> Vec<String> {
        let mut v: Vec<String> = fields.iter().map(|s| s.to_string()).collect();
        v.sort();
        v
    }

    #[test]
    fn recipe_schema_fields_are_the_readers_fields() {
        let (_, text) = &all_schemas()[0];
        let schema: serde_json::Value = serde_json::from_str(text).unwrap();
        assert_eq!(properties(&schema, None), sorted(RECIPE_FIELDS));
        assert_eq!(properties(&schema, Some("PourDoc")), sorted(POUR_FIELDS));
        assert_eq!(properties(&schema, Some("ParameterDoc")), sorted(PARAMETER_FIELDS));
        assert_eq!(properties(&schema, Some("SourceDoc")), sorted(SOURCE_FIELDS));
    }
}
