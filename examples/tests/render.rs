//! `needle-insertion --render` and `palpation --render` write frames that show what they claim
//! (feature `render`; `.ci/run` runs this with the feature and a software adapter).
#![cfg(feature = "render")]

use std::path::Path;
use std::process::Command;

use haptix_viz::colors;

/// Runs an example binary; `None` (test skipped, reason printed) only when the machine has no
/// graphics adapter at all and `HAPTIX_VIZ_REQUIRE_ADAPTER` is unset.
fn run(bin: &str, args: &[&str]) -> Option<String> {
    let out = Command::new(bin)
        .args(args)
        .output()
        .expect("run the example");
    let stderr = String::from_utf8_lossy(&out.stderr);
    if !out.status.success()
        && stderr.contains("no graphics adapter")
        && std::env::var_os("HAPTIX_VIZ_REQUIRE_ADAPTER").is_none()
    {
        eprintln!("SKIPPED: {stderr}");
        return None;
    }
    assert!(out.status.success(), "{bin} failed: {stderr}");
    Some(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// Width, height and RGBA pixels of a PNG.
fn decode(path: &Path) -> (u32, u32, Vec<u8>) {
    let mut decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())),
    ));
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder.read_info().expect("a PNG");
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("a frame");
    assert_eq!(info.color_type, png::ColorType::Rgba, "{}", path.display());
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

/// Whether pixel `p` is colour `c` within 3 per channel.
fn near(p: &[u8], c: [u8; 4]) -> bool {
    (0..3).all(|k| p[k].abs_diff(c[k]) <= 3)
}

/// Pixels of colour `c` outside the legend panel (top right).
fn count(img: &(u32, u32, Vec<u8>), c: [u8; 4]) -> usize {
    let (w, _, px) = img;
    px.chunks_exact(4)
        .enumerate()
        .filter(|(i, p)| {
            let (x, y) = (*i as u32 % w, *i as u32 / w);
            !(x > 470 && y < 150) && near(p, c)
        })
        .count()
}

#[test]
fn needle_insertion_renders_the_kc_run_with_all_three_force_arrows() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    let args = ["--quiet", "--subjects", "2", "--trials", "1", "--render", d];
    let Some(stdout) = run(env!("CARGO_BIN_EXE_needle-insertion"), &args) else {
        return;
    };
    assert!(stdout.contains("exp2_KC_peak_cutaneous.png"), "{stdout}");
    let img = decode(&dir.path().join("exp2_KC_peak_cutaneous.png"));
    assert_eq!((img.0, img.1), (640, 480));
    for (c, what, at_least) in [
        (colors::DESIRED, "desired", 100),
        (colors::APPLIED, "applied", 100),
        (colors::CUTANEOUS, "cutaneous", 100),
        (colors::NEEDLE, "needle", 300),
        (colors::CONSTRAINT, "constraint", 10_000),
        (colors::TISSUE, "tissue", 10_000),
    ] {
        let n = count(&img, c);
        assert!(n >= at_least, "{what}: {n} pixels, expected >= {at_least}");
    }
}

#[test]
fn palpation_renders_one_frame_per_method_in_the_foam() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    let args = ["--quiet", "--duration", "2", "--render", d];
    if run(env!("CARGO_BIN_EXE_palpation"), &args).is_none() {
        return;
    }
    for method in ["direct", "spring-adaptor", "Kelvin-Voigt", "Hunt-Crossley"] {
        let img = decode(&dir.path().join(format!("trial1_{method}_deepest.png")));
        assert_eq!((img.0, img.1), (640, 480));
        assert!(count(&img, colors::TISSUE) > 10_000, "{method}: the foam");
        assert_eq!(
            count(&img, colors::CONSTRAINT),
            0,
            "{method}: no constraint"
        );
        assert!(
            count(&img, colors::APPLIED) > 50,
            "{method}: the force arrow"
        );
        // At 60 px/N the master's 3 N stay inside the frame: no arrow reaches row 0.
        let clipped = img.2[..640 * 4]
            .chunks_exact(4)
            .any(|p| near(p, colors::DESIRED) || near(p, colors::APPLIED));
        assert!(!clipped, "{method}: a force arrow runs off the top");
    }
}
