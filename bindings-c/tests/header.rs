//! The checked-in header must be exactly what the pinned cbindgen generates from the sources.

use std::path::Path;

#[test]
fn header_is_fresh() {
    let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config =
        cbindgen::Config::from_file(crate_dir.join("cbindgen.toml")).expect("cbindgen.toml");
    let bindings = cbindgen::Builder::new()
        .with_crate(crate_dir)
        .with_config(config)
        .generate()
        .expect("cbindgen generates the header");
    let mut generated = Vec::new();
    bindings.write(&mut generated);
    let path = crate_dir.join("include/haptix.h");
    if std::env::var_os("HAPTIX_BLESS").is_some() {
        std::fs::write(&path, &generated).expect("write header");
        return;
    }
    let checked_in = std::fs::read(&path).unwrap_or_default();
    assert!(
        checked_in == generated,
        "bindings-c/include/haptix.h is stale: regenerate it with\n  HAPTIX_BLESS=1 cargo test -p haptix-c --test header"
    );
}

#[test]
fn every_name_is_prefixed() {
    let header =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("include/haptix.h"))
            .unwrap();
    for line in header.lines() {
        let line = line.trim_start();
        let name = if let Some(rest) = line.strip_prefix("#define ") {
            rest.split_whitespace().next()
        } else if let Some(rest) = line.strip_prefix("typedef struct ") {
            rest.split_whitespace().next()
        } else {
            None
        };
        if let Some(name) = name {
            assert!(
                name.starts_with("HAPTIX_") || name.starts_with("haptix_"),
                "{name} in haptix.h has no haptix_/HAPTIX_ prefix: exclude it in bindings-c/cbindgen.toml"
            );
        }
    }
}
