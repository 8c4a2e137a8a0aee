//! Frames per second of offscreen rendering: one full frame (geometry on the GPU, read-back, text
//! on the CPU) per iteration, at the needle view's 640 x 480; and the same plus PNG encoding.
//!
//! `cargo bench -p haptix-viz --bench fps`; criterion reports the time per frame, the summary line
//! printed first gives frames per second directly.

use std::hint::black_box;
use std::time::Instant;

use criterion::{Criterion, criterion_group, criterion_main};
use haptix::units::Vec3;
use haptix_viz::{Renderer, Scene, VizConfig};

fn scene(i: u32) -> Scene {
    let z = 0.001 * f64::from(i % 50);
    Scene {
        t: f64::from(i) * 1e-3,
        master: Vec3::new(0.0, 0.0, z),
        tool: Vec3::new(0.0, 0.0, z),
        tissue_surface: Some(0.0),
        constraint: Some(0.050),
        force_desired: Vec3::new(0.0, 0.0, -0.6),
        force_applied: Vec3::new(0.0, 0.0, -0.5),
        force_cutaneous: Vec3::new(0.0, 0.0, -0.2),
    }
}

fn fps(c: &mut Criterion) {
    let cfg = VizConfig::needle();
    let mut r = match Renderer::new(&cfg) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("SKIPPED: {e}");
            return;
        }
    };
    let info = r.adapter_info().clone();
    // A plain measurement first, so the figure is there without reading criterion's output.
    let n = 200;
    let start = Instant::now();
    for i in 0..n {
        black_box(r.render(&scene(i)).unwrap());
    }
    let per = start.elapsed().as_secs_f64() / f64::from(n);
    println!(
        "haptix-viz: {:.0} frames/s offscreen ({} x {}, {} {:?}, {:.2} ms per frame)",
        1.0 / per,
        cfg.width,
        cfg.height,
        info.name,
        info.backend,
        per * 1e3
    );

    let mut i = 0;
    c.bench_function("render 640x480", |b| {
        b.iter(|| {
            i += 1;
            black_box(r.render(&scene(i)).unwrap())
        })
    });
    let dir = std::env::temp_dir().join(format!("haptix-viz-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("frame.png");
    c.bench_function("render 640x480 + PNG", |b| {
        b.iter(|| {
            i += 1;
            r.render_png(&scene(i), &path).unwrap()
        })
    });
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, fps);
criterion_main!(benches);
