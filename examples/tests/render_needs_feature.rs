//! Without the `render` feature, `--render` is refused before any work, naming the feature.
#![cfg(not(feature = "render"))]

use std::process::Command;

#[test]
fn render_without_the_feature_names_the_feature_to_enable() {
    for bin in [
        env!("CARGO_BIN_EXE_needle-insertion"),
        env!("CARGO_BIN_EXE_palpation"),
    ] {
        let out = Command::new(bin)
            .args(["--quiet", "--render", "/nonexistent/frames"])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{bin}");
        assert!(stderr.contains("--features render"), "{bin}: {stderr}");
        assert!(!std::path::Path::new("/nonexistent/frames").exists());
    }
}
