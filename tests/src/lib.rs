//! Shared helpers of the integration tests: where the built plugin files and C fixtures are.

pub mod alloc;

use std::path::{Path, PathBuf};
use std::time::SystemTime;

/// The cargo output folder of this build profile (`target/debug`), where `cargo build --workspace`
/// puts the plugin files (`libhaptix_sim_plugin.so`, the panicking fixture) and the example binaries.
pub fn artifact_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/debug/deps/<test> -> target/debug
    exe.parent()
        .and_then(|p| p.parent())
        .expect("target folder")
        .to_path_buf()
}

/// A shared library built by this workspace, by crate name; panics with the command to build it.
pub fn built_library(lib_name: &str) -> PathBuf {
    let p = artifact_dir().join(format!(
        "{}{lib_name}{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    ));
    assert!(
        p.is_file(),
        "{} is missing: build the workspace first (`cargo build --workspace`, part of the README's test command)",
        p.display()
    );
    assert_fresh(&p);
    p
}

/// Fails when a built plugin file is older than the sources it is built from: `cargo test` alone does
/// not rebuild cdylibs of other crates, and a stale file gives confusing failures.
fn assert_fresh(built: &Path) {
    assert_built_after(built, &["sdk/src", "plugins", "tests/fixtures"]);
}

/// Fails when `built` is older than any `.rs` file under `source_dirs` (relative to the workspace
/// root), naming the newer source and the command that rebuilds it.
pub fn assert_built_after(built: &Path, source_dirs: &[&str]) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root");
    let built_at = std::fs::metadata(built)
        .and_then(|m| m.modified())
        .expect("mtime");
    let mut newest: Option<(SystemTime, PathBuf)> = None;
    let mut stack: Vec<PathBuf> = source_dirs.iter().map(|d| root.join(d)).collect();
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in entries.flatten() {
            let path = e.path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|x| x == "rs")
                && let Ok(t) = e.metadata().and_then(|m| m.modified())
                && newest.as_ref().is_none_or(|(n, _)| t > *n)
            {
                newest = Some((t, path));
            }
        }
    }
    if let Some((t, src)) = newest {
        assert!(
            t <= built_at,
            "{} is older than {}: rebuild with `cargo build --workspace` (the README's test command does)",
            built.display(),
            src.display()
        );
    }
}

/// The sim plugin file.
pub fn sim_plugin() -> PathBuf {
    built_library("haptix_sim_plugin")
}

/// The panicking fixture plugin file (named so that folder scans skip it).
pub fn panicking_plugin() -> PathBuf {
    built_library("haptix_fixture_panicking")
}

/// An example binary built by this workspace.
pub fn example_binary(name: &str) -> PathBuf {
    let p = artifact_dir().join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    assert!(
        p.is_file(),
        "{} is missing: run `cargo build --workspace` first",
        p.display()
    );
    p
}

/// The folder of C fixtures built by `tests/build.rs`.
pub fn fixtures() -> PathBuf {
    PathBuf::from(env!("HAPTIX_TEST_FIXTURES"))
}

/// The C plugin of docs/writing-a-plugin.md, built by `tests/build.rs`.
pub fn doc_c_plugin() -> PathBuf {
    fixtures().join("plugins/libspring_c_plugin.so")
}

/// A deliberately broken plugin built from tests/c/broken_plugin.c.
pub fn broken_plugin(name: &str) -> PathBuf {
    fixtures().join(format!("broken/lib{name}_plugin.so"))
}
