//! Cached pipeline stages: a stage runs `spf args…` unless its key is unchanged.
//!
//! The key hashes the command line, the stage's input files and the *source* of the code the
//! stage runs: the workspace crates it names with all their workspace dependencies (found
//! with `cargo metadata`), the `spf-cli` files of its command, `Cargo.lock` and the manifests.
//! It does not hash the `spf` binary, which changes with every line of any crate: a change to
//! the network redoes training, evaluation and filtering, not the simulations and labels.

use std::cell::RefCell;
use std::collections::hash_map::DefaultHasher;
use std::collections::{BTreeSet, HashMap};
use std::hash::{Hash, Hasher};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, bail};
use serde_json::Value;

/// The code a stage runs.
#[derive(Debug, Clone, Copy)]
pub struct Code {
    /// Workspace crates the command calls (their workspace dependencies are added).
    pub crates: &'static [&'static str],
    /// The command's files in `spf-cli/src`.
    pub cli_files: &'static [&'static str],
}

/// `spf-cli` files every command compiles with.
const CLI_COMMON: &[&str] = &["main.rs", "lib.rs", "cmd/mod.rs"];

/// `spf sim`.
pub const SIM: Code = Code {
    crates: &["spf-sim", "spf-footholds", "spf-io"],
    cli_files: &["cmd/sim.rs", "record.rs"],
};
/// `spf labels`.
pub const LABELS: Code = Code {
    crates: &[
        "spf-dataset",
        "spf-footholds",
        "spf-gp",
        "spf-project",
        "spf-io",
    ],
    cli_files: &["cmd/labels.rs", "labels.rs", "config.rs", "png.rs"],
};
/// `spf map`.
pub const MAP: Code = Code {
    crates: &["spf-map", "spf-footholds", "spf-io"],
    cli_files: &["cmd/map.rs", "map.rs", "labels.rs", "config.rs", "png.rs"],
};
/// `spf train`.
pub const TRAIN: Code = Code {
    crates: &["spf-net"],
    cli_files: &["cmd/train.rs"],
};
/// `spf eval`.
pub const EVAL: Code = Code {
    crates: &["spf-net", "spf-fuse", "spf-map"],
    cli_files: &["cmd/eval.rs", "eval.rs", "png.rs"],
};
/// `spf filter`.
pub const FILTER: Code = Code {
    crates: &["spf-net", "spf-fuse", "spf-io"],
    cli_files: &[
        "cmd/filter.rs",
        "filter.rs",
        "eval.rs",
        "net_support.rs",
        "config.rs",
        "labels.rs",
        "png.rs",
    ],
};

/// Runs stages with one `spf` binary in one workspace.
pub struct Stages {
    spf: PathBuf,
    root: PathBuf,
    /// Workspace crate → (its folder, its workspace dependencies).
    crates: HashMap<String, (PathBuf, Vec<String>)>,
    /// Source hash per crate folder, computed once.
    hashed: RefCell<HashMap<String, u64>>,
}

impl Stages {
    /// Read the workspace's crate graph with `cargo metadata`.
    pub fn new(root: &Path, spf: &Path) -> anyhow::Result<Stages> {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let out = Command::new(cargo)
            .args([
                "metadata",
                "--format-version",
                "1",
                "--no-deps",
                "--offline",
            ])
            .current_dir(root)
            .output()
            .context("running cargo metadata")?;
        if !out.status.success() {
            bail!(
                "cargo metadata failed: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        let meta: Value = serde_json::from_slice(&out.stdout).context("parsing cargo metadata")?;
        let mut crates = HashMap::new();
        for p in meta["packages"].as_array().into_iter().flatten() {
            let name = p["name"].as_str().unwrap_or_default().to_owned();
            let dir = Path::new(p["manifest_path"].as_str().unwrap_or_default())
                .parent()
                .map(Path::to_path_buf)
                .unwrap_or_default();
            let deps = p["dependencies"]
                .as_array()
                .into_iter()
                .flatten()
                .filter(|d| d["path"].is_string())
                .filter_map(|d| d["name"].as_str().map(str::to_owned))
                .collect();
            crates.insert(name, (dir, deps));
        }
        Ok(Stages {
            spf: spf.to_path_buf(),
            root: root.to_path_buf(),
            crates,
            hashed: RefCell::new(HashMap::new()),
        })
    }

    /// The named crates and every workspace crate they depend on, sorted.
    fn closure(&self, names: &[&str]) -> anyhow::Result<BTreeSet<String>> {
        let mut out = BTreeSet::new();
        let mut todo: Vec<String> = names.iter().map(|s| s.to_string()).collect();
        while let Some(n) = todo.pop() {
            let (_, deps) = self
                .crates
                .get(&n)
                .with_context(|| format!("`{n}` is not a workspace crate"))?;
            if out.insert(n.clone()) {
                todo.extend(deps.iter().cloned());
            }
        }
        Ok(out)
    }

    fn crate_hash(&self, name: &str) -> anyhow::Result<u64> {
        if let Some(h) = self.hashed.borrow().get(name) {
            return Ok(*h);
        }
        let (dir, _) = &self.crates[name];
        let mut h = DefaultHasher::new();
        hash_tree(&mut h, dir, dir)?;
        let v = h.finish();
        self.hashed.borrow_mut().insert(name.to_owned(), v);
        Ok(v)
    }

    /// The hash of `code`'s source.
    pub fn code_hash(&self, code: Code) -> anyhow::Result<u64> {
        let mut h = DefaultHasher::new();
        for c in self.closure(code.crates)? {
            c.hash(&mut h);
            self.crate_hash(&c)?.hash(&mut h);
        }
        let cli = self.root.join("spf-cli");
        let files = CLI_COMMON.iter().chain(code.cli_files);
        for f in files.map(|f| cli.join("src").join(f)).chain([
            cli.join("Cargo.toml"),
            self.root.join("Cargo.toml"),
            self.root.join("Cargo.lock"),
        ]) {
            f.strip_prefix(&self.root).unwrap_or(&f).hash(&mut h);
            file_hash(&mut h, &f)?;
        }
        Ok(h.finish())
    }

    /// Run `spf args…` unless `marker` holds the key of (args, inputs, code); returns
    /// (seconds, cached). With `stdout_to`, the command's standard output goes there.
    pub fn run(
        &self,
        args: &[String],
        inputs: &[&Path],
        code: Code,
        marker: &Path,
        label: &str,
        stdout_to: Option<&Path>,
    ) -> anyhow::Result<(f64, bool)> {
        self.run_cleaning(args, inputs, code, marker, label, stdout_to, None)
    }

    /// [`Stages::run`] into an output folder that is emptied first when the stage runs, so
    /// that nothing of an earlier run of another shape stays beside the new output (a one-seed
    /// model's files beside the `seed_*` folders of a several-seed run, say). `marker` may lie
    /// inside `dir`.
    pub fn run_in_fresh_dir(
        &self,
        args: &[String],
        inputs: &[&Path],
        code: Code,
        marker: &Path,
        label: &str,
        dir: &Path,
    ) -> anyhow::Result<(f64, bool)> {
        self.run_cleaning(args, inputs, code, marker, label, None, Some(dir))
    }

    #[allow(clippy::too_many_arguments)]
    fn run_cleaning(
        &self,
        args: &[String],
        inputs: &[&Path],
        code: Code,
        marker: &Path,
        label: &str,
        stdout_to: Option<&Path>,
        clean: Option<&Path>,
    ) -> anyhow::Result<(f64, bool)> {
        let mut h = DefaultHasher::new();
        self.code_hash(code)?.hash(&mut h);
        args.hash(&mut h);
        for i in inputs {
            file_hash(&mut h, i)?;
        }
        let key = format!("{:016x}", h.finish());
        if std::fs::read_to_string(marker).is_ok_and(|k| k.trim() == key) {
            eprintln!("[cached] {label}");
            return Ok((0.0, true));
        }
        eprintln!("[run]    {label}");
        if let Some(dir) = clean {
            if dir.exists() {
                std::fs::remove_dir_all(dir)
                    .with_context(|| format!("emptying {}", dir.display()))?;
            }
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        let start = Instant::now();
        let mut cmd = Command::new(&self.spf);
        cmd.args(args);
        if let Some(p) = stdout_to {
            let f =
                std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?;
            cmd.stdout(f);
        }
        let status = cmd
            .status()
            .with_context(|| format!("running {}", self.spf.display()))?;
        if !status.success() {
            bail!(
                "{label} failed ({status}): {} {}",
                self.spf.display(),
                args.join(" ")
            );
        }
        std::fs::write(marker, key).with_context(|| format!("writing {}", marker.display()))?;
        Ok((start.elapsed().as_secs_f64(), false))
    }
}

fn file_hash(h: &mut DefaultHasher, p: &Path) -> anyhow::Result<()> {
    let bytes = std::fs::read(p).with_context(|| format!("hashing {}", p.display()))?;
    bytes.hash(h);
    Ok(())
}

/// Hash every file under `dir` (sorted; `target` folders and hidden entries skipped) with its
/// path relative to `base`.
fn hash_tree(h: &mut DefaultHasher, base: &Path, dir: &Path) -> anyhow::Result<()> {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("listing {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| !n.starts_with('.') && n != "target")
        })
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            hash_tree(h, base, &p)?;
        } else {
            p.strip_prefix(base).unwrap_or(&p).hash(h);
            file_hash(h, &p)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stages() -> Stages {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
        Stages::new(root, Path::new("spf")).unwrap()
    }

    #[test]
    fn a_stage_depends_on_its_crates_and_their_workspace_dependencies() {
        let s = stages();
        let c = s.closure(&["spf-net"]).unwrap();
        // spf-net's manifest names spf-kernels, spf-dataset and spf-types as path dependencies.
        for dep in ["spf-net", "spf-kernels", "spf-dataset", "spf-types"] {
            assert!(c.contains(dep), "{dep} missing from {c:?}");
        }
        assert!(!c.contains("spf-sim"));
        assert!(s.closure(&["no-such-crate"]).is_err());
        // Different code, different keys; the same code, the same key.
        let (sim, train) = (s.code_hash(SIM).unwrap(), s.code_hash(TRAIN).unwrap());
        assert_ne!(sim, train);
        assert_eq!(sim, stages().code_hash(SIM).unwrap());
    }
}
