//! Renders known scenes offscreen and checks the images by their content: colours at the rows and
//! columns the camera puts things at, with a tolerance for driver differences (no golden files).
//!
//! Skipped, with the reason printed, only when no graphics adapter exists at all; set
//! `HAPTIX_VIZ_REQUIRE_ADAPTER=1` (CI does) to make that a failure instead.

use haptix::record::{CsvSink, McapSink, RecordSink, Side, TickRecord};
use haptix::units::Vec3;
use haptix_viz::{Renderer, RgbaImage, Scene, VizConfig, VizError, colors};

fn renderer_or_skip(cfg: &VizConfig) -> Option<Renderer> {
    match Renderer::new(cfg) {
        Ok(r) => {
            let i = r.adapter_info();
            eprintln!(
                "adapter: {} ({:?}, {:?}, {})",
                i.name, i.backend, i.device_type, i.driver_info
            );
            Some(r)
        }
        Err(VizError::NoAdapter(m)) if std::env::var_os("HAPTIX_VIZ_REQUIRE_ADAPTER").is_none() => {
            eprintln!("SKIPPED: no graphics adapter on this machine: {m}");
            None
        }
        Err(e) => panic!("creating the renderer: {e}"),
    }
}

/// Whether `p` is `c` within `tol` per channel (RGB; alpha is always opaque here).
fn near(p: [u8; 4], c: [u8; 4], tol: u8) -> bool {
    (0..3).all(|k| p[k].abs_diff(c[k]) <= tol)
}

fn assert_color(img: &RgbaImage, x: u32, y: u32, c: [u8; 4], what: &str) {
    let p = img.pixel(x, y);
    assert!(
        near(p, c, 3),
        "{what}: pixel ({x}, {y}) is {p:?}, expected {c:?}"
    );
}

/// Pixels of colour `c` in columns `x0..x1`, rows `y0..y1`.
fn count(img: &RgbaImage, (x0, x1): (u32, u32), (y0, y1): (u32, u32), c: [u8; 4]) -> usize {
    let mut n = 0;
    for y in y0..y1 {
        for x in x0..x1 {
            n += usize::from(near(img.pixel(x, y), c, 3));
        }
    }
    n
}

/// Pixels brighter than 180 in every channel (text) in columns `x0..x1`, rows `y0..y1`.
fn bright(img: &RgbaImage, (x0, x1): (u32, u32), (y0, y1): (u32, u32)) -> usize {
    (y0..y1)
        .flat_map(|y| (x0..x1).map(move |x| (x, y)))
        .filter(|&(x, y)| img.pixel(x, y)[..3].iter().all(|&v| v > 180))
        .count()
}

/// The rows (min, max) of pixels of colour `c` in the column band `x0..x1`.
fn rows_of(img: &RgbaImage, (x0, x1): (u32, u32), c: [u8; 4]) -> Option<(u32, u32)> {
    let rows: Vec<u32> = (0..img.height())
        .filter(|&y| (x0..x1).any(|x| near(img.pixel(x, y), c, 3)))
        .collect();
    Some((*rows.first()?, *rows.last()?))
}

/// The known scene: 640 x 480, z = 0 at row 160, 4000 px/m, 100 px/N, the tool at column 400 and
/// the handle at column 200.
fn known_scene() -> Scene {
    Scene {
        t: 12.345,
        master: Vec3::new(0.0, 0.0, -0.010),       // row 120
        tool: Vec3::new(0.0, 0.0, 0.020),          // tip at row 240
        tissue_surface: Some(0.0),                 // row 160
        constraint: Some(0.050),                   // row 360
        force_desired: Vec3::new(0.0, 0.0, -0.6),  // 60 px up from the handle, column 182
        force_applied: Vec3::new(0.0, 0.0, -0.4),  // 40 px up, column 200
        force_cutaneous: Vec3::new(0.0, 0.0, 0.3), // 30 px down, column 218
    }
}

#[test]
fn a_known_needle_scene_has_everything_where_the_camera_puts_it() {
    let cfg = VizConfig::needle();
    let Some(mut r) = renderer_or_skip(&cfg) else {
        return;
    };
    let img = r.render(&known_scene()).unwrap();
    assert_eq!((img.width(), img.height()), (640, 480));

    // Background at the top corners (the time stamp and legend keep off them).
    assert_color(&img, 0, 0, colors::BACKGROUND, "top-left corner");
    assert_color(&img, 639, 0, colors::BACKGROUND, "top-right corner");
    assert_color(&img, 50, 100, colors::BACKGROUND, "above the tissue");

    // The tissue surface line at row 160, the tissue below it, the constraint from row 360.
    assert_color(&img, 50, 160, colors::SURFACE, "tissue surface");
    assert_color(&img, 50, 200, colors::TISSUE, "tissue body");
    assert_color(
        &img,
        50,
        357,
        colors::TISSUE,
        "tissue just above the constraint",
    );
    assert_color(&img, 50, 362, colors::CONSTRAINT, "constraint plane");
    assert_color(&img, 50, 479, colors::CONSTRAINT, "beyond the constraint");
    let (top, _) = rows_of(&img, (40, 60), colors::CONSTRAINT).unwrap();
    assert!(
        (359..=361).contains(&top),
        "constraint starts at row {top}, expected 360"
    );

    // The needle: a bar at column 400 from the top down to its tip at row 240, tissue below.
    let (n0, n1) = rows_of(&img, (398, 402), colors::NEEDLE).unwrap();
    assert!(n0 <= 1, "the needle starts at the top, row {n0}");
    assert!(
        (238..=241).contains(&n1),
        "needle tip at row {n1}, expected 240"
    );
    assert_color(&img, 400, 230, colors::NEEDLE, "needle shaft");
    assert_color(&img, 400, 250, colors::TISSUE, "below the needle tip");
    assert_color(&img, 410, 230, colors::TISSUE, "beside the needle");

    // The master handle: a square around (200, 120).
    assert_color(&img, 200, 124, colors::MASTER, "master handle");
    // (the applied arrow starts at the handle's centre, so test below it)

    // Each force arrow in its colour, outside the legend, along its expected rows.
    let (d0, d1) = rows_of(&img, (176, 189), colors::DESIRED).unwrap();
    assert!(
        (58..=62).contains(&d0) && (118..=121).contains(&d1),
        "desired arrow rows {d0}..{d1}, expected 60..120"
    );
    let (a0, _) = rows_of(&img, (194, 207), colors::APPLIED).unwrap();
    assert!(
        (78..=82).contains(&a0),
        "applied arrow tip at row {a0}, expected 80"
    );
    let (_, c1) = rows_of(&img, (212, 225), colors::CUTANEOUS).unwrap();
    assert!(
        (148..=151).contains(&c1),
        "cutaneous arrow tip at row {c1}, expected 150"
    );
    let outside_legend = (0, 470);
    for (c, what) in [
        (colors::DESIRED, "desired"),
        (colors::APPLIED, "applied"),
        (colors::CUTANEOUS, "cutaneous"),
    ] {
        let n = count(&img, outside_legend, (0, 480), c);
        assert!(n > 60, "{what} arrow: only {n} pixels of {c:?}");
    }

    // The legend: a swatch of every colour in the panel at the top right, and label text.
    for c in [
        colors::DESIRED,
        colors::APPLIED,
        colors::CUTANEOUS,
        colors::MASTER,
        colors::CONSTRAINT,
    ] {
        assert!(
            count(&img, (482, 632), (8, 140), c) >= 100,
            "legend swatch {c:?}"
        );
    }
    // Label text right of the swatches, and the time stamp top left: white, anti-aliased.
    let labels = bright(&img, (506, 632), (8, 140));
    assert!(labels > 100, "legend labels: {labels} bright pixels");
    let stamp = bright(&img, (8, 120), (8, 30));
    assert!(stamp > 20, "time stamp text: {stamp} bright pixels");
}

#[test]
fn zero_forces_draw_no_arrows_and_the_legend_can_be_off() {
    let mut cfg = VizConfig::needle();
    cfg.legend = false;
    cfg.time_stamp = false;
    let Some(mut r) = renderer_or_skip(&cfg) else {
        return;
    };
    let scene = Scene {
        force_desired: Vec3::ZERO,
        force_applied: Vec3::ZERO,
        force_cutaneous: Vec3::ZERO,
        ..known_scene()
    };
    let img = r.render(&scene).unwrap();
    for c in [
        colors::DESIRED,
        colors::APPLIED,
        colors::CUTANEOUS,
        colors::PANEL,
    ] {
        assert_eq!(
            count(&img, (0, 640), (0, 480), c),
            0,
            "colour {c:?} without forces or legend"
        );
    }
    assert_color(&img, 20, 20, colors::BACKGROUND, "no time stamp");
    assert_color(&img, 600, 30, colors::BACKGROUND, "no legend");
}

#[test]
fn a_palpation_scene_has_z_up_and_no_constraint() {
    let cfg = VizConfig::palpation();
    let Some(mut r) = renderer_or_skip(&cfg) else {
        return;
    };
    let scene = Scene {
        tool: Vec3::new(0.0, 0.0, -0.010), // 10 mm into the foam: row 280
        master: Vec3::new(0.0, 0.0, -0.010),
        tissue_surface: cfg.tissue_surface,
        constraint: cfg.constraint,
        force_applied: Vec3::new(0.0, 0.0, 1.0), // up: 60 px above the handle
        ..Scene::default()
    };
    let img = r.render(&scene).unwrap();
    assert_color(&img, 50, 240, colors::SURFACE, "foam surface at row 240");
    assert_color(&img, 50, 470, colors::TISSUE, "foam below");
    assert_eq!(
        count(&img, (0, 470), (0, 480), colors::CONSTRAINT),
        0,
        "no constraint"
    );
    let (_, n1) = rows_of(&img, (398, 402), colors::NEEDLE).unwrap();
    assert!(
        (278..=281).contains(&n1),
        "tool tip at row {n1}, expected 280"
    );
    let (a0, _) = rows_of(&img, (194, 207), colors::APPLIED).unwrap();
    assert!(
        (218..=222).contains(&a0),
        "upward applied arrow tip at row {a0}, expected 220"
    );
}

#[test]
fn frames_are_repeatable_and_a_renderer_serves_many() {
    let cfg = VizConfig::needle();
    let Some(mut r) = renderer_or_skip(&cfg) else {
        return;
    };
    let a = r.render(&known_scene()).unwrap();
    let moved = Scene {
        tool: Vec3::new(0.0, 0.0, 0.040),
        ..known_scene()
    };
    let b = r.render(&moved).unwrap();
    let c = r.render(&known_scene()).unwrap();
    assert_eq!(a, c, "the same scene renders the same on one renderer");
    assert_ne!(a, b);
    let (_, tip) = rows_of(&b, (398, 402), colors::NEEDLE).unwrap();
    assert!(
        (318..=321).contains(&tip),
        "moved tip at row {tip}, expected 320"
    );
}

fn png_pixels(path: &std::path::Path) -> RgbaImage {
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut reader = dec.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgba);
    buf.truncate(info.buffer_size());
    RgbaImage::from_raw(info.width, info.height, buf).unwrap()
}

/// A recording of 20 ticks at 1 kHz, both sides: the needle goes 1 mm deeper every tick from 10 mm.
fn write_recording(sink: Box<dyn RecordSink>) {
    let mut sink = sink;
    for tick in 0..20u64 {
        let t = tick as f64 * 1e-3;
        let z = 0.010 + tick as f64 * 1e-3;
        let master = TickRecord {
            side: Side::Master,
            tick,
            t,
            position: Vec3::new(0.0, 0.0, z),
            force_desired: Vec3::new(0.0, 0.0, -0.5),
            force_applied: Vec3::new(0.0, 0.0, -0.4),
            fingertip_force: Vec3::new(0.0, 0.0, -0.3),
            ..TickRecord::default()
        };
        let slave = TickRecord {
            side: Side::Slave,
            tick,
            t,
            position: Vec3::new(0.0, 0.0, z),
            ..TickRecord::default()
        };
        sink.write(&master).unwrap();
        sink.write(&slave).unwrap();
    }
    sink.finish().unwrap();
}

#[test]
fn a_recording_renders_to_a_png_sequence_and_one_instant() {
    let cfg = VizConfig::needle();
    if renderer_or_skip(&cfg).is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    for ext in ["csv", "mcap"] {
        let rec = dir.path().join(format!("run.{ext}"));
        let sink: Box<dyn RecordSink> = if ext == "csv" {
            Box::new(CsvSink::create(&rec).unwrap())
        } else {
            Box::new(McapSink::create(&rec).unwrap())
        };
        write_recording(sink);

        let out = dir.path().join(format!("frames-{ext}"));
        let files = haptix_viz::render_recording(&rec, &out, 5, &cfg).unwrap();
        let names: Vec<String> = files
            .iter()
            .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            names,
            [
                "frame_00000000.png",
                "frame_00000005.png",
                "frame_00000010.png",
                "frame_00000015.png"
            ],
            "{ext}"
        );
        // Tick 10: the needle tip 20 mm deep, at row 160 + 80 = 240.
        let img = png_pixels(&files[2]);
        let (_, tip) = rows_of(&img, (398, 402), colors::NEEDLE).unwrap();
        assert!(
            (238..=241).contains(&tip),
            "{ext}: tip at row {tip}, expected 240"
        );
        assert!(
            count(&img, (0, 470), (0, 480), colors::CUTANEOUS) > 30,
            "{ext}: cutaneous arrow"
        );

        // The instant nearest 7.2 ms is tick 7: 17 mm deep, row 228.
        let one = dir.path().join(format!("instant-{ext}.png"));
        let scene = haptix_viz::render_instant(&rec, 0.0072, &one, &cfg).unwrap();
        assert!((scene.tool.z - 0.017).abs() < 1e-12, "{ext}: {scene:?}");
        let img = png_pixels(&one);
        let (_, tip) = rows_of(&img, (398, 402), colors::NEEDLE).unwrap();
        assert!(
            (226..=229).contains(&tip),
            "{ext}: instant tip at row {tip}, expected 228"
        );
    }
    let recs = haptix::record::read_records(dir.path().join("run.csv")).unwrap();
    let scenes = haptix_viz::scenes_from_records(&recs, &cfg);
    assert_eq!(scenes.len(), 20);
    assert_eq!(scenes[7].1, Scene::from_records(&recs[14], &recs[15], &cfg));
    assert_eq!(scenes[7].1.force_cutaneous, Vec3::new(0.0, 0.0, -0.3));
    let err =
        haptix_viz::render_recording(dir.path().join("run.csv"), dir.path(), 0, &cfg).unwrap_err();
    assert!(err.to_string().contains("every_n_ticks"), "{err}");
    let err = haptix_viz::render_recording(dir.path().join("missing.csv"), dir.path(), 1, &cfg)
        .unwrap_err();
    assert!(matches!(err, VizError::Record(_)), "{err}");
}

#[test]
fn the_example_entry_points_write_pngs() {
    if renderer_or_skip(&VizConfig::needle()).is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("needle.png");
    haptix_viz::render_needle_frame(&known_scene(), &p).unwrap();
    let img = png_pixels(&p);
    assert_color(&img, 50, 362, colors::CONSTRAINT, "needle frame constraint");
    let p = dir.path().join("palpation.png");
    haptix_viz::render_palpation_frame(&Scene::default(), &p).unwrap();
    assert_eq!(png_pixels(&p).width(), 640);
}

#[test]
fn bad_image_sizes_are_refused() {
    let mut cfg = VizConfig::needle();
    cfg.width = 0;
    let err = Renderer::new(&cfg).unwrap_err();
    assert!(matches!(err, VizError::Config(_)), "{err}");
}

/// Without an EGL vendor driver (GLVND told to load none) the command fails, naming what to install.
#[test]
fn without_a_driver_the_error_names_what_is_missing() {
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_haptix-viz"))
        .args(["--demo", dir.path().join("x.png").to_str().unwrap()])
        .env(
            "__EGL_VENDOR_LIBRARY_FILENAMES",
            "/nonexistent/egl-vendor.json",
        )
        .env("WGPU_BACKEND", "gl")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    if out.status.success() {
        eprintln!(
            "this libEGL ignores __EGL_VENDOR_LIBRARY_FILENAMES (not GLVND): nothing to check"
        );
        return;
    }
    assert!(
        stderr.contains("no graphics adapter")
            && stderr.contains("libegl-mesa0")
            && stderr.contains("llvmpipe"),
        "{stderr}"
    );
    assert!(!dir.path().join("x.png").exists());
}
