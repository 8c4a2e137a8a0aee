//! Gives `libhaptix.so` its SONAME, `libhaptix.so.<major>`, with the major of the ABI
//! (`HAPTIX_ABI_VERSION_MAJOR` in sdk/src/abi.rs), so a program linked to it records the SONAME and
//! not a path (docs/c-api.md, Install). The link name `libhaptix.so.<major>` is also made in the
//! build's output folder, next to `libhaptix.so`, so programs linked there run from there.

use std::path::{Path, PathBuf};

/// `HAPTIX_ABI_VERSION_MAJOR`'s value, read from the SDK's sources.
fn abi_major(sdk_src: &Path) -> u32 {
    let abi = sdk_src.join("abi.rs");
    println!("cargo:rerun-if-changed={}", abi.display());
    let text = std::fs::read_to_string(&abi).unwrap_or_default();
    text.lines()
        .find_map(|l| {
            l.trim()
                .strip_prefix("pub const HAPTIX_ABI_VERSION_MAJOR: u32 = ")?
                .strip_suffix(';')?
                .parse()
                .ok()
        })
        .unwrap_or_else(|| {
            panic!(
                "no `pub const HAPTIX_ABI_VERSION_MAJOR: u32 = N;` in {}",
                abi.display()
            )
        })
}

fn main() {
    let here = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap());
    let major = abi_major(&here.join("../sdk/src"));
    match std::env::var("CARGO_CFG_TARGET_OS").as_deref() {
        Ok("linux") | Ok("freebsd") | Ok("netbsd") | Ok("openbsd") => {
            let soname = format!("libhaptix.so.{major}");
            println!("cargo:rustc-cdylib-link-arg=-Wl,-soname,{soname}");
            // OUT_DIR is <profile>/build/haptix-c-<hash>/out; the library lands in <profile>.
            let out = PathBuf::from(std::env::var("OUT_DIR").unwrap());
            if let Some(profile) = out.ancestors().nth(3) {
                let link = profile.join(&soname);
                if std::fs::read_link(&link).ok().as_deref() != Some(Path::new("libhaptix.so")) {
                    let _ = std::fs::remove_file(&link);
                    #[cfg(unix)]
                    let _ = std::os::unix::fs::symlink("libhaptix.so", &link);
                }
            }
        }
        Ok("macos") => {
            println!(
                "cargo:rustc-cdylib-link-arg=-Wl,-install_name,@rpath/libhaptix.{major}.dylib"
            );
        }
        _ => {}
    }
}
