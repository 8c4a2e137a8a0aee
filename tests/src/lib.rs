//! Shared helpers of the integration tests: where the built plugin files and C fixtures are.

use std::path::PathBuf;

/// The cargo output folder of this build profile (`target/debug`), where `cargo build --workspace`
/// puts the plugin files (`libhaptix_sim_plugin.so`, the panicking fixture) and the example binaries.
pub fn artifact_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/debug/deps/<test> -> target/debug
    exe.parent().and_then(|p| p.parent()).expect("target folder").to_path_buf()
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
    p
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
    assert!(p.is_file(), "{} is missing: run `cargo build --workspace` first", p.display());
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
