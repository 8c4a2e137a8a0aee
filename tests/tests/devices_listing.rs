//! The `devices` example under a plugin that found no device: it says so per plugin, and why, in
//! the table and in the JSON (`error`). The Omega 3 plugin file (discovered in the example's own
//! folder) runs against the stand-in DHD library with no device attached.

use std::process::Command;

use haptix_tests::{built_library, example_binary};

fn devices(args: &[&str], dhd: &std::path::Path) -> String {
    let out = Command::new(example_binary("devices"))
        .args(args)
        .env_remove("HAPTIX_PLUGIN_PATH")
        .env("HAPTIX_DHD_LIB", dhd)
        .env("HAPTIX_STANDIN_DHD_DEVICES", "0")
        .env("HAPTIX_HD_LIB", "/nonexistent/libHD.so")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn a_plugin_without_devices_says_no_device_found_and_why() {
    let dir = tempfile::tempdir().unwrap();
    let dhd = dir.path().join("libdhd.so");
    std::fs::copy(built_library("haptix_standin_dhd"), &dhd).unwrap();
    // Built before the example runs, so that discovery finds it next to the example.
    built_library("haptix_omega3_plugin");

    let v: serde_json::Value = serde_json::from_str(&devices(&["--json"], &dhd)).unwrap();
    let plugins = v["plugins"].as_array().unwrap();
    let omega = plugins
        .iter()
        .find(|p| p["name"] == "omega3")
        .expect("the omega3 plugin file is listed");
    assert_eq!(omega["devices"], serde_json::json!([]));
    let why = omega["error"].as_str().expect("an error saying why");
    assert!(why.starts_with("no device found: "), "{why}");
    assert!(
        why.contains("no device found (DHD error 5)"),
        "and why: {why}"
    );
    assert_eq!(why.matches("not found: ").count(), 1, "one prefix: {why}");
    // A plugin whose vendor library is missing cannot enumerate at all, and says so.
    let omni = plugins
        .iter()
        .find(|p| p["name"] == "phantom-omni")
        .unwrap();
    let e = omni["error"].as_str().unwrap();
    assert!(
        e.starts_with("cannot enumerate: ") && e.contains("libHD.so"),
        "{e}"
    );
    // The sim has devices: no error.
    let sim = plugins.iter().find(|p| p["name"] == "sim").unwrap();
    assert!(sim["error"].is_null(), "{sim}");

    let text = devices(&[], &dhd);
    let section = text
        .split("\nplugin ")
        .find(|s| s.starts_with("omega3 "))
        .expect("an omega3 section");
    assert!(section.contains(&format!("  {why}")), "{section}");
}
