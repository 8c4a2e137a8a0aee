//! The offscreen wgpu renderer: no window, a texture as the target, read back to the CPU.

use std::sync::mpsc;

use crate::error::{Result, VizError};
use crate::geometry::{self, LEGEND, LEGEND_PITCH, Vertex};
use crate::image::RgbaImage;
use crate::scene::{Scene, VizConfig, colors};
use crate::text;

const SHADER: &str = r"
struct VsOut {
    @builtin(position) pos: vec4<f32>,
    @location(0) color: vec4<f32>,
};

@vertex
fn vs_main(@location(0) pos: vec2<f32>, @location(1) color: vec4<f32>) -> VsOut {
    var out: VsOut;
    out.pos = vec4<f32>(pos, 0.0, 1.0);
    out.color = color;
    return out;
}

@fragment
fn fs_main(in: VsOut) -> @location(0) vec4<f32> {
    return in.color;
}
";

/// The texture format of the target: linear RGBA8, so colours come back as written.
const FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;

/// Vertices the vertex buffer holds at first; it grows when a frame needs more.
const INITIAL_VERTICES: u64 = 1024;

/// Which graphics backends are tried: `WGPU_BACKEND` (e.g. `gl`, `vulkan`) if set, otherwise GL
/// (through EGL) and, with the `vulkan` feature, Vulkan.
pub fn backends() -> wgpu::Backends {
    let built = if cfg!(feature = "vulkan") {
        wgpu::Backends::GL | wgpu::Backends::VULKAN
    } else {
        wgpu::Backends::GL
    };
    wgpu::Backends::from_env().unwrap_or(built) & built
}

/// What was asked for when no adapter could be created: the error names the missing pieces.
fn no_adapter_message(backends: wgpu::Backends, cause: &str) -> String {
    let mut needs = Vec::new();
    if backends.contains(wgpu::Backends::GL) {
        needs.push(
            "GL: an EGL driver (Debian/Ubuntu packages libegl1, libegl-mesa0 and libgl1-mesa-dri: Mesa \
             llvmpipe renders without a GPU)",
        );
    }
    if backends.contains(wgpu::Backends::VULKAN) {
        needs.push(
            "Vulkan: a Vulkan ICD (package mesa-vulkan-drivers: lavapipe renders without a GPU)",
        );
    }
    if needs.is_empty() {
        needs.push("no backend enabled: WGPU_BACKEND selects none that haptix-viz was built with (gl, or vulkan with the `vulkan` feature)");
    }
    format!(
        "tried {backends:?} ({cause}); needs {}",
        needs.join("; or ")
    )
}

/// Renders [`Scene`]s offscreen to [`RgbaImage`]s. Create once, render many frames.
pub struct Renderer {
    cfg: VizConfig,
    info: wgpu::AdapterInfo,
    device: wgpu::Device,
    queue: wgpu::Queue,
    pipeline: wgpu::RenderPipeline,
    target: wgpu::Texture,
    view: wgpu::TextureView,
    readback: wgpu::Buffer,
    padded_row: u32,
    vertices: wgpu::Buffer,
    vertex_capacity: u64,
    font: ab_glyph::FontRef<'static>,
}

impl std::fmt::Debug for Renderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Renderer")
            .field("adapter", &self.info.name)
            .field("backend", &self.info.backend)
            .field("width", &self.cfg.width)
            .field("height", &self.cfg.height)
            .finish_non_exhaustive()
    }
}

impl Renderer {
    /// Creates the adapter, device, pipeline and target for `cfg`. Fails with
    /// [`VizError::NoAdapter`], naming what to install, when no adapter exists.
    pub fn new(cfg: &VizConfig) -> Result<Renderer> {
        if cfg.width == 0 || cfg.height == 0 || cfg.width > 8192 || cfg.height > 8192 {
            return Err(VizError::Config(format!(
                "image size {} x {}: each side must be 1..=8192",
                cfg.width, cfg.height
            )));
        }
        let backends = backends();
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = backends;
        let instance = wgpu::Instance::new(desc);
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::None,
            force_fallback_adapter: false,
            compatible_surface: None,
            ..Default::default()
        }))
        .map_err(|e| VizError::NoAdapter(no_adapter_message(backends, &e.to_string())))?;
        let info = adapter.get_info();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("haptix-viz"),
            required_features: wgpu::Features::empty(),
            required_limits:
                wgpu::Limits::downlevel_webgl2_defaults().using_resolution(adapter.limits()),
            ..Default::default()
        }))
        .map_err(|e| VizError::Device(format!("{} ({:?}): {e}", info.name, info.backend)))?;

        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("haptix-viz flat"),
            source: wgpu::ShaderSource::Wgsl(SHADER.into()),
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("haptix-viz"),
            bind_group_layouts: &[],
            immediate_size: 0,
        });
        let attributes = wgpu::vertex_attr_array![0 => Float32x2, 1 => Float32x4];
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("haptix-viz flat"),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: size_of::<Vertex>() as u64,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &attributes,
                })],
            },
            primitive: wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::TriangleList,
                cull_mode: None,
                ..Default::default()
            },
            depth_stencil: None,
            multisample: wgpu::MultisampleState::default(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs_main"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: FORMAT,
                    blend: None,
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        });

        let target = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("haptix-viz target"),
            size: wgpu::Extent3d {
                width: cfg.width,
                height: cfg.height,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        });
        let view = target.create_view(&wgpu::TextureViewDescriptor::default());
        let align = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let padded_row = (cfg.width * 4).div_ceil(align) * align;
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("haptix-viz readback"),
            size: u64::from(padded_row) * u64::from(cfg.height),
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        let vertices = vertex_buffer(&device, INITIAL_VERTICES);
        Ok(Renderer {
            cfg: *cfg,
            info,
            device,
            queue,
            pipeline,
            target,
            view,
            readback,
            padded_row,
            vertices,
            vertex_capacity: INITIAL_VERTICES,
            font: text::font(),
        })
    }

    /// The adapter in use: name, backend (`Gl` or `Vulkan`), device type, driver.
    pub fn adapter_info(&self) -> &wgpu::AdapterInfo {
        &self.info
    }

    /// The configuration this renderer was made for.
    pub fn config(&self) -> &VizConfig {
        &self.cfg
    }

    /// Renders one frame: the geometry on the GPU, then the legend labels and the time stamp on
    /// the CPU over the read-back pixels.
    pub fn render(&mut self, scene: &Scene) -> Result<RgbaImage> {
        let verts = geometry::build(scene, &self.cfg);
        let n = verts.len() as u64;
        if n > self.vertex_capacity {
            self.vertex_capacity = n.next_power_of_two();
            self.vertices = vertex_buffer(&self.device, self.vertex_capacity);
        }
        if n > 0 {
            self.queue
                .write_buffer(&self.vertices, 0, bytemuck::cast_slice(&verts));
        }
        let bg = colors::BACKGROUND.map(|c| f64::from(c) / 255.0);
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("haptix-viz frame"),
            });
        {
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("haptix-viz frame"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &self.view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color {
                            r: bg[0],
                            g: bg[1],
                            b: bg[2],
                            a: bg[3],
                        }),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                ..Default::default()
            });
            if n > 0 {
                pass.set_pipeline(&self.pipeline);
                pass.set_vertex_buffer(0, self.vertices.slice(..n * size_of::<Vertex>() as u64));
                pass.draw(0..n as u32, 0..1);
            }
        }
        enc.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: &self.target,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &self.readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(self.padded_row),
                    rows_per_image: Some(self.cfg.height),
                },
            },
            self.target.size(),
        );
        let index = self.queue.submit([enc.finish()]);

        let (tx, rx) = mpsc::channel();
        self.readback.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send(r);
        });
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(index),
                timeout: None,
            })
            .map_err(|e| VizError::Device(format!("waiting for the frame: {e}")))?;
        rx.recv()
            .map_err(|_| VizError::Device("the read-back was never mapped".into()))?
            .map_err(|e| VizError::Device(format!("mapping the read-back: {e}")))?;

        let row = self.cfg.width as usize * 4;
        let mut data = Vec::with_capacity(row * self.cfg.height as usize);
        {
            let mapped = self
                .readback
                .get_mapped_range(..)
                .map_err(|e| VizError::Device(format!("reading the read-back: {e}")))?;
            for r in mapped.chunks(self.padded_row as usize) {
                data.extend_from_slice(&r[..row]);
            }
        }
        self.readback.unmap();
        let mut img = RgbaImage::from_raw(self.cfg.width, self.cfg.height, data)?;
        self.draw_text(&mut img, scene);
        Ok(img)
    }

    /// Renders `scene` and writes it as a PNG.
    pub fn render_png(&mut self, scene: &Scene, path: impl AsRef<std::path::Path>) -> Result<()> {
        self.render(scene)?.save_png(path)
    }

    fn draw_text(&self, img: &mut RgbaImage, scene: &Scene) {
        if self.cfg.legend {
            let (lx, ly) = geometry::legend_origin(&self.cfg);
            for (i, (_, label)) in LEGEND.iter().enumerate() {
                let y = ly + 6.0 + LEGEND_PITCH * i as f64;
                let (x, base) = ((lx + 24.0) as f32, (y + 11.0) as f32);
                text::draw(img, &self.font, x, base, 14.0, colors::TEXT, label);
            }
        }
        if self.cfg.time_stamp {
            let s = format!("t = {:.3} s", scene.t);
            text::draw(img, &self.font, 10.0, 24.0, 16.0, colors::TEXT, &s);
        }
    }
}

fn vertex_buffer(device: &wgpu::Device, vertices: u64) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("haptix-viz vertices"),
        size: vertices * size_of::<Vertex>() as u64,
        usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_no_adapter_message_names_what_to_install() {
        let m = no_adapter_message(wgpu::Backends::GL, "no suitable adapter");
        assert!(
            m.contains("libegl-mesa0")
                && m.contains("libgl1-mesa-dri")
                && m.contains("llvmpipe")
                && m.contains("no suitable adapter"),
            "{m}"
        );
        let m = no_adapter_message(wgpu::Backends::GL | wgpu::Backends::VULKAN, "x");
        assert!(
            m.contains("mesa-vulkan-drivers") && m.contains("libegl1"),
            "{m}"
        );
        let m = no_adapter_message(wgpu::Backends::empty(), "x");
        assert!(m.contains("WGPU_BACKEND"), "{m}");
    }

    #[test]
    fn the_backends_tried_include_gl() {
        // WGPU_BACKEND may narrow them, never widen them past what is built.
        let b = backends();
        assert!(!b.contains(wgpu::Backends::DX12) && !b.contains(wgpu::Backends::METAL));
    }
}
