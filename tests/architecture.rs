//! Keeps `docs/ARCHITECTURE.md` true. A map that names a crate, folder or
//! module that is gone, or leaves out a crate that exists, misleads the
//! next reader more than no map; so every name in backticks is checked
//! against the tree, every workspace crate must be named, and each crate's
//! dependencies must stay inside the doc's dependency rules.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Inline code spans outside fenced blocks. Fenced blocks hold commands and
/// drawings whose paths (`target/…`) need not exist in a fresh clone.
fn code_spans(doc: &str) -> Vec<&str> {
    let mut spans = Vec::new();
    let mut fenced = false;
    for line in doc.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if fenced {
            continue;
        }
        spans.extend(line.split('`').skip(1).step_by(2));
    }
    spans
}

/// A span that reads as a path inside the repository: relative, plain
/// characters, at least one `/`. `../shared` is beside the checkout, not in it.
fn is_repo_path(span: &str) -> bool {
    span.contains('/')
        && !span.starts_with('/')
        && !span.starts_with('.')
        && span.chars().all(|c| c.is_ascii_alphanumeric() || "_-./".contains(c))
}

/// Workspace crates by directory name (`relay-proto`), from `crates/*/Cargo.toml`.
fn crate_dirs(root: &Path) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for e in fs::read_dir(root.join("crates")).expect("crates/ is readable").flatten() {
        if e.path().join("Cargo.toml").is_file() {
            out.insert(e.file_name().to_string_lossy().into_owned());
        }
    }
    out
}

/// Every name in `doc` that does not exist under `root`: paths (each path's
/// first folder and the whole path), and `crate::module` names of workspace
/// crates (the module's file or folder under that crate's `src/`).
fn stale_names(doc: &str, root: &Path) -> Vec<String> {
    let crates = crate_dirs(root);
    let mut stale = Vec::new();
    for span in code_spans(doc) {
        if is_repo_path(span) {
            let first = span.split('/').next().unwrap_or_default();
            if !root.join(first).is_dir() {
                stale.push(format!("`{span}`: no top-level folder `{first}/`"));
            } else if !root.join(span.trim_end_matches('/')).exists() {
                stale.push(format!("`{span}`: no such path"));
            }
            continue;
        }
        let mut parts = span.split("::");
        let (Some(krate), Some(module)) = (parts.next(), parts.next()) else { continue };
        let dir = krate.replace('_', "-");
        let is_module = !module.is_empty()
            && module.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_');
        if !crates.contains(&dir) || !is_module {
            continue;
        }
        let src = root.join("crates").join(&dir).join("src");
        if !src.join(format!("{module}.rs")).is_file() && !src.join(module).join("mod.rs").is_file() {
            stale.push(format!("`{span}`: no module `{module}` in crates/{dir}/src"));
        }
    }
    stale
}

/// The doc's dependency rules: the first fenced block after the
/// `dependency-rules` marker, one `crate  dep, dep` row per crate (`—` for none).
fn dependency_rules(doc: &str) -> BTreeMap<String, BTreeSet<String>> {
    let after = doc.split_once("dependency-rules").map(|(_, rest)| rest).unwrap_or_default();
    let block = after.split("```").nth(1).unwrap_or_default();
    let mut rules = BTreeMap::new();
    for line in block.lines().skip(2) {
        let Some((name, deps)) = line.trim().split_once(char::is_whitespace) else { continue };
        let allowed =
            deps.split(',').map(str::trim).filter(|d| !d.is_empty() && *d != "—").map(String::from).collect();
        rules.insert(name.to_string(), allowed);
    }
    rules
}

/// The workspace crates a Cargo.toml lists under `[dependencies]` (not dev).
fn workspace_deps(manifest: &str, crates: &BTreeSet<String>) -> BTreeSet<String> {
    let mut in_deps = false;
    let mut out = BTreeSet::new();
    for line in manifest.lines().map(str::trim) {
        if line.starts_with('[') {
            in_deps = line == "[dependencies]";
            continue;
        }
        let key = line.split(['=', '.', ' ']).next().unwrap_or_default();
        if in_deps && crates.contains(key) {
            out.insert(key.to_string());
        }
    }
    out
}

/// Each crate's dependencies outside its row, and crates with no row.
fn dependency_violations(
    rules: &BTreeMap<String, BTreeSet<String>>,
    deps: &BTreeMap<String, BTreeSet<String>>,
) -> Vec<String> {
    let mut out = Vec::new();
    for (krate, used) in deps {
        match rules.get(krate) {
            None => out.push(format!("crates/{krate} has no row in the dependency rules")),
            Some(allowed) => out.extend(
                used.difference(allowed)
                    .map(|d| format!("crates/{krate} depends on {d}, which its row does not allow")),
            ),
        }
    }
    out
}

fn architecture() -> String {
    fs::read_to_string(root().join("docs/ARCHITECTURE.md")).expect("docs/ARCHITECTURE.md is readable")
}

#[test]
fn every_name_in_the_architecture_exists() {
    let stale = stale_names(&architecture(), &root());
    assert!(stale.is_empty(), "docs/ARCHITECTURE.md names what is not there:\n{}", stale.join("\n"));
}

#[test]
fn every_crate_is_in_the_architecture() {
    let doc = architecture();
    let named: BTreeSet<&str> = code_spans(&doc).into_iter().collect();
    let missing: Vec<String> =
        crate_dirs(&root()).into_iter().filter(|c| !named.contains(format!("crates/{c}").as_str())).collect();
    assert!(missing.is_empty(), "docs/ARCHITECTURE.md does not name `crates/…` for: {missing:?}");
}

#[test]
fn dependencies_follow_the_architecture() {
    let root = root();
    let crates = crate_dirs(&root);
    let deps: BTreeMap<String, BTreeSet<String>> = crates
        .iter()
        .map(|c| {
            let manifest = fs::read_to_string(root.join("crates").join(c).join("Cargo.toml"))
                .expect("a crate's Cargo.toml is readable");
            (c.clone(), workspace_deps(&manifest, &crates))
        })
        .collect();
    let rules = dependency_rules(&architecture());
    assert!(rules.len() >= 2, "no dependency rules found in docs/ARCHITECTURE.md");
    let bad = dependency_violations(&rules, &deps);
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

// The checks above must be able to fail: each is run here on a text or a
// manifest that breaks it.

#[test]
fn a_missing_folder_crate_path_or_module_is_reported() {
    let doc = "Read `crates/nosuch`, then `nowhere/`, `crates/fap/src/nosuch.rs` and `sender::nosuch`.\n\
               Fine: `crates/fap`, `web/`, `proto/SPEC.md`, `fap::codec`, `receiver::model`, `tracker::Params`, `../shared/data`.\n\
               ```\n`crates/fenced_is_skipped`\n```\n";
    let stale = stale_names(doc, &root());
    assert_eq!(stale.len(), 4, "{stale:#?}");
    for name in ["crates/nosuch", "nowhere/", "crates/fap/src/nosuch.rs", "sender::nosuch"] {
        assert!(stale.iter().any(|s| s.contains(name)), "{name} not reported: {stale:#?}");
    }
}

#[test]
fn a_dependency_outside_the_rules_is_reported() {
    let doc = "<!-- dependency-rules -->\n```text\ncrate  may depend on\nfap    —\nsender fap\n```\n";
    let rules = dependency_rules(doc);
    assert_eq!(rules["sender"], BTreeSet::from(["fap".to_string()]));
    let crates: BTreeSet<String> = ["fap", "sender", "server"].map(String::from).into();
    let manifest = "[dependencies]\nfap.workspace = true\nserver = { path = \"../server\" }\n\n[dev-dependencies]\nsender.workspace = true\n";
    let deps = BTreeMap::from([
        ("sender".to_string(), workspace_deps(manifest, &crates)),
        ("fap".to_string(), BTreeSet::new()),
        ("server".to_string(), BTreeSet::new()),
    ]);
    let bad = dependency_violations(&rules, &deps);
    assert_eq!(
        bad,
        [
            "crates/sender depends on server, which its row does not allow",
            "crates/server has no row in the dependency rules"
        ]
    );
}
