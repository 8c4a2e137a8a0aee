//! C builds at test time for the process-end and plugin-latch tests: the probe plugin of
//! `tests/src/c/probe_plugin.c` and small C hosts linked to `libhaptix.so`. Included by the tests
//! that use it with `#[path]` (each test file is its own crate).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

fn compiler() -> Command {
    let c = cc::Build::new()
        .cargo_metadata(false)
        .cargo_warnings(false)
        .target(env!("HAPTIX_TEST_TARGET"))
        .host(env!("HAPTIX_TEST_HOST"))
        .opt_level(0)
        .get_compiler();
    let mut cmd = Command::new(c.path());
    cmd.args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]);
    cmd.arg("-I").arg(root().join("bindings-c/include"));
    cmd
}

fn run(mut cmd: Command, what: &str) {
    let out = cmd.output().expect("run the C compiler");
    assert!(
        out.status.success(),
        "compiling {what} failed:\n{cmd:?}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Builds the probe plugin into `dir` (as `libprobe_plugin.so`) and returns its path.
pub fn probe_plugin(dir: &Path) -> PathBuf {
    let out = dir.join(format!(
        "{}probe_plugin{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    ));
    let mut cmd = compiler();
    cmd.args(["-fPIC", "-shared", "-fvisibility=hidden"]);
    cmd.arg("-o")
        .arg(&out)
        .arg(root().join("tests/src/c/probe_plugin.c"))
        .arg("-lm");
    run(cmd, "the probe plugin");
    out
}

/// Builds a C host program from `source` into `dir/name`, linked to this profile's `libhaptix.so`.
pub fn c_host(dir: &Path, name: &str, source: &str) -> PathBuf {
    let src = dir.join(format!("{name}.c"));
    std::fs::write(&src, source).unwrap();
    let exe = dir.join(name);
    let lib = haptix_tests::built_library("haptix")
        .parent()
        .expect("target folder")
        .to_path_buf();
    let mut cmd = compiler();
    cmd.arg(&src).arg("-o").arg(&exe);
    cmd.arg("-L").arg(&lib).arg("-lhaptix");
    cmd.arg(format!("-Wl,-rpath,{}", lib.display()));
    cmd.arg("-lm");
    run(cmd, name);
    exe
}
