//! The [`ProfileLibrary`]: every known material and container, found by a case-insensitive
//! id or alias in which spaces, underscores and hyphens are the same (`Dark Soy Sauce`,
//! `dark_soy_sauce` and `dark-soy-sauce` name one profile).
//!
//! It starts from the built-in profiles ([`ProfileLibrary::builtin`]) and takes a user's
//! directory on top ([`ProfileLibrary::with_dir`]): a user profile with a built-in id
//! replaces that profile (a lab recalibrates its own honey); any other clash of names is an
//! error, because a recipe's name must mean one thing.

use std::collections::HashMap;
use std::path::Path;

use super::builtin;
use super::{
    check_container, check_material, issue_at, ContainerProfile, MaterialFile, MaterialProfile,
};
use crate::language::diagnostic::{closest, Diagnostics, Issue, Source};
use crate::language::yaml::de::from_node;
use crate::language::yaml::Node;
use crate::language::yaml::{collect_yaml_files, detect_kind, parse_text, read_text, DocKind};

/// Lower case, words joined by single hyphens: the form in which names are compared.
pub fn normalize_name(name: &str) -> String {
    name.split(|c: char| c.is_whitespace() || c == '-' || c == '_')
        .filter(|w| !w.is_empty())
        .map(str::to_lowercase)
        .collect::<Vec<_>>()
        .join("-")
}

/// Materials and containers by name.
#[derive(Debug, Clone, Default)]
pub struct ProfileLibrary {
    materials: Vec<MaterialProfile>,
    containers: Vec<ContainerProfile>,
    material_names: HashMap<String, usize>,
    container_names: HashMap<String, usize>,
}

/// One name table of the library.
struct Table<'a, T> {
    items: &'a mut Vec<T>,
    names: &'a mut HashMap<String, usize>,
}

impl<T> Table<'_, T> {
    /// Adds or (when `replace` and the id is taken) replaces an entry; the error names the
    /// alias index (`None` for the id) that clashes and with what.
    fn insert(
        &mut self,
        id: &str,
        aliases: &[String],
        item: T,
        replace: bool,
    ) -> Result<(), (Option<usize>, String)> {
        let key = normalize_name(id);
        let slot = match self.names.get(&key) {
            Some(&i) if replace => {
                self.names.retain(|_, v| *v != i);
                Some(i)
            }
            Some(_) => return Err((None, key)),
            None => None,
        };
        let index = slot.unwrap_or(self.items.len());
        for (n, a) in aliases.iter().enumerate() {
            let a = normalize_name(a);
            if self.names.get(&a).is_some_and(|&i| i != index) {
                return Err((Some(n), a));
            }
        }
        self.names.insert(key, index);
        for a in aliases {
            self.names.insert(normalize_name(a), index);
        }
        match slot {
            Some(i) => self.items[i] = item,
            None => self.items.push(item),
        }
        Ok(())
    }
}

impl ProfileLibrary {
    /// A library with no profiles.
    pub fn empty() -> ProfileLibrary {
        ProfileLibrary::default()
    }

    /// The shipped profiles of `recipes/materials` and `recipes/containers`, compiled in.
    /// An error here means a shipped file is broken (a test guards against it).
    pub fn builtin() -> Result<ProfileLibrary, Diagnostics> {
        let mut lib = ProfileLibrary::empty();
        let mut errors = Diagnostics::default();
        for (path, text) in builtin::MATERIALS.iter().chain(builtin::CONTAINERS) {
            if let Err(d) = lib.add_text(Path::new(path), text, false) {
                errors.extend(d);
            }
        }
        if errors.is_empty() {
            Ok(lib)
        } else {
            Err(errors)
        }
    }

    /// This library plus the profiles in `dir` (recursively, `*.yaml` and `*.yml`).
    pub fn with_dir(mut self, dir: &Path) -> Result<ProfileLibrary, Diagnostics> {
        let files = collect_yaml_files(&[dir.to_path_buf()]).map_err(Diagnostics::from)?;
        let mut errors = Diagnostics::default();
        for path in files {
            let text = match read_text(&path) {
                Ok(t) => t,
                Err(d) => {
                    errors.extend(d);
                    continue;
                }
            };
            if let Err(d) = self.add_text(&path, &text, true) {
                errors.extend(d);
            }
        }
        if errors.is_empty() {
            Ok(self)
        } else {
            Err(errors)
        }
    }

    /// Reads one profile file (material or container) into the library.
    pub fn add_text(&mut self, path: &Path, text: &str, replace: bool) -> Result<(), Diagnostics> {
        let source = Source { path, text };
        let root = parse_text(text).map_err(|i| source.diagnostics(vec![i]))?;
        let result = match detect_kind(&root) {
            Ok(DocKind::Material) => self.add_material_node(&root, replace),
            Ok(DocKind::Container) => self.add_container_node(&root, replace),
            Ok(other) => Err(vec![Issue::new(
                "not-a-profile",
                format!(
                    "a profile directory holds materials and containers, not a {}",
                    other.name()
                ),
            )
            .at(root.span)]),
            Err(i) => Err(vec![i]),
        };
        result.map_err(|issues| source.diagnostics(issues))
    }

    fn add_material_node(&mut self, root: &Node, replace: bool) -> Result<(), Vec<Issue>> {
        let file: MaterialFile = from_node(root)?;
        let m = check_material(root, file)?;
        let (id, aliases) = (m.id.clone(), m.aliases.clone());
        let mut t = Table { items: &mut self.materials, names: &mut self.material_names };
        t.insert(&id, &aliases, m, replace)
            .map_err(|clash| vec![clash_issue(root, "material", "material", clash)])
    }

    fn add_container_node(&mut self, root: &Node, replace: bool) -> Result<(), Vec<Issue>> {
        let c: ContainerProfile = from_node(root)?;
        check_container(root, &c)?;
        let (id, aliases) = (c.id.clone(), c.aliases.clone());
        let mut t = Table { items: &mut self.containers, names: &mut self.container_names };
        t.insert(&id, &aliases, c, replace)
            .map_err(|clash| vec![clash_issue(root, "container", "container", clash)])
    }

    /// Parses and checks a material file without adding it (for `validate`).
    pub fn check_material_node(root: &Node) -> Result<MaterialProfile, Vec<Issue>> {
        let file: MaterialFile = from_node(root)?;
        check_material(root, file)
    }

    /// Parses and checks a container file without adding it (for `validate`).
    pub fn check_container_node(root: &Node) -> Result<ContainerProfile, Vec<Issue>> {
        let c: ContainerProfile = from_node(root)?;
        check_container(root, &c)?;
        Ok(c)
    }

    pub fn material(&self, name: &str) -> Option<&MaterialProfile> {
        self.material_names.get(&normalize_name(name)).map(|&i| &self.materials[i])
    }

    pub fn container(&self, name: &str) -> Option<&ContainerProfile> {
        self.container_names.get(&normalize_name(name)).map(|&i| &self.containers[i])
    }

    pub fn materials(&self) -> &[MaterialProfile] {
        &self.materials
    }

    pub fn containers(&self) -> &[ContainerProfile] {
        &self.containers
    }

    /// The known material name closest to `name`, for `did you mean`.
    pub fn suggest_material(&self, name: &str) -> Option<&str> {
        closest(&normalize_name(name), self.material_names.keys().map(String::as_str))
    }

    pub fn suggest_container(&self, name: &str) -> Option<&str> {
        closest(&normalize_name(name), self.container_names.keys().map(String::as_str))
    }
}

fn clash_issue(
    root: &Node,
    key: &str,
    what: &str,
    (alias, name): (Option<usize>, String),
) -> Issue {
    let (path, message) = match alias {
        None => {
            (vec![key.to_string()], format!("another {what} already has the id or alias '{name}'"))
        }
        Some(i) => (
            vec!["aliases".to_string(), i.to_string()],
            format!("the alias '{name}' already names another {what}"),
        ),
    };
    let path: Vec<&str> = path.iter().map(String::as_str).collect();
    issue_at(root, &path, Issue::new("name-clash", message))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_library_loads_all_fourteen_materials_and_the_containers() {
        let lib = ProfileLibrary::builtin().unwrap_or_else(|d| panic!("{d}"));
        assert_eq!(lib.materials().len(), 14);
        for id in ["a", "B", "c", "d", "e", "f"] {
            assert!(lib.container(id).is_some(), "container {id}");
        }
        assert_eq!(lib.material("Dark Soy Sauce").unwrap().id, "dark-soy-sauce");
        assert_eq!(lib.material("soy sauce").unwrap().id, "dark-soy-sauce");
        assert_eq!(lib.material("job's tears").map(|m| m.id.as_str()), Some("coix"));
        assert_eq!(lib.suggest_material("mlik"), Some("milk"));
    }

    #[test]
    fn embedded_lists_name_every_shipped_file() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        for (dir, list) in [
            ("materials", builtin::MATERIALS),
            ("containers", builtin::CONTAINERS),
            ("stations", builtin::STATIONS),
        ] {
            let mut on_disk: Vec<String> = std::fs::read_dir(root.join("recipes").join(dir))
                .unwrap()
                .map(|e| format!("recipes/{dir}/{}", e.unwrap().file_name().to_string_lossy()))
                .collect();
            on_disk.sort();
            let mut embedded: Vec<String> = list.iter().map(|(p, _)| p.to_string()).collect();
            embedded.sort();
            assert_eq!(embedded, on_disk, "update profile/builtin.rs");
        }
    }

    #[test]
    fn user_profiles_replace_builtin_ids_but_alias_clashes_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let honey = builtin::MATERIALS.iter().find(|(p, _)| p.ends_with("honey.yaml")).unwrap().1;
        std::fs::write(dir.path().join("honey.yaml"), honey.replace("value: 1.42", "value: 1.40"))
            .unwrap();
        let lib = ProfileLibrary::builtin().unwrap().with_dir(dir.path()).unwrap();
        assert_eq!(lib.material("honey").unwrap().density_g_per_ml(), 1.40);
        assert_eq!(lib.materials().len(), 14);

        let clash = honey.replace("material: honey", "material: my-honey");
        std::fs::write(dir.path().join("honey.yaml"), clash).unwrap();
        let err = ProfileLibrary::builtin().unwrap().with_dir(dir.path()).unwrap_err();
        assert_eq!(err.0[0].issue.code, "name-clash", "{err}");
        assert_eq!(err.0[0].issue.path.as_deref(), Some("aliases.0"));
    }
}
