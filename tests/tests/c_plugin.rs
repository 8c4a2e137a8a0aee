//! The C plugin of docs/writing-a-plugin.md, built from the page by tests/build.rs with
//! `-std=c99 -Wall -Wextra -Werror -pedantic`, loaded and driven by the Rust host.

use haptix::device::{master_of, slave_of};
use haptix::plugin::{LoadedPlugin, Plugin};
use haptix::{DeviceStatus, ErrorKind, MasterCommand, Roles, Vec3};
use haptix_tests::doc_c_plugin;

#[test]
fn the_documented_c_plugin_loads_and_drives() {
    let p = LoadedPlugin::load(doc_c_plugin()).unwrap();
    assert_eq!((p.name(), p.version()), ("spring-c", "1.0.0"));
    let devs = p.enumerate().unwrap();
    assert_eq!(devs.len(), 1);
    assert_eq!(
        (devs[0].id.as_str(), devs[0].roles),
        ("handle", Roles::MASTER)
    );
    assert_eq!(p.open("nope", "").unwrap_err().kind(), ErrorKind::NotFound);

    let mut d = p.open("handle", "").unwrap();
    assert_eq!(d.info().serial, "C-0001");
    assert_eq!(d.info().limits.max_force, 2.0);
    assert_eq!(d.status(), DeviceStatus::Idle);
    let e = master_of(d.as_mut()).unwrap().read().unwrap_err();
    assert_eq!(e.kind(), ErrorKind::NotStarted);
    assert!(slave_of(d.as_mut()).is_err());

    d.start(1000.0).unwrap();
    let m = master_of(d.as_mut()).unwrap();
    // 5 N asked, 2 N rendered (clamped, direction kept).
    let s = m
        .exchange(Some(&MasterCommand {
            force: Vec3::new(0.0, 0.0, 5.0),
        }))
        .unwrap();
    assert_eq!(s.force, Vec3::new(0.0, 0.0, 2.0));
    // 0.1 kg on 50 N/m under 2 N: oscillates between 0 and 2 F / k = 80 mm, period 2 pi sqrt(m/k).
    let mut zmax = 0.0f64;
    for _ in 0..500 {
        zmax = zmax.max(m.read().unwrap().position.z);
    }
    assert!((zmax - 0.08).abs() < 0.08 * 0.02, "peak {zmax}");

    // NaN: refused before it crosses (host side), output zeroed.
    let e = m
        .exchange(Some(&MasterCommand {
            force: Vec3::new(f64::NAN, 0.0, 0.0),
        }))
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::NotFinite);
    assert_eq!(m.read().unwrap().force, Vec3::ZERO);
    d.stop().unwrap();
    assert_eq!(d.status(), DeviceStatus::Idle);
    // The plugin's own message comes through `last_error`.
    let e = master_of(d.as_mut()).unwrap().read().unwrap_err();
    assert!(e.to_string().contains("not started"), "{e}");
}
