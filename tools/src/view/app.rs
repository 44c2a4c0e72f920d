//! The viewer's event loop (winit): opens the window, makes the `Gpu` and the `Swapchain` on it,
//! and each turn of the loop feeds due script events and window input through `controls`, renders
//! the next batch of lens samples (`progressive`), composes the tone-mapped image with its
//! readout, and presents it. Place: the top of `dofray view`; owns the teardown order (swapchain,
//! engine and device, window).

use std::path::Path;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use dofray_engine::image_io;
use dofray_engine::scene::{self, Camera, Focus, Scene};
use dofray_engine::{Glass, RenderSettings, Tracer};
use winit::application::ApplicationHandler;
use winit::dpi::PhysicalSize;
use winit::event::{ElementState, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::{ActiveEventLoop, ControlFlow, EventLoop};
use winit::keyboard::{Key, NamedKey};
use winit::window::{Window, WindowId};

use super::compose::Composed;
use super::controls::{self, Action, Gesture, Input, Mouse};
use super::gpu::Gpu;
use super::progressive::Progressive;
use super::readout;
use super::script::{self, Script};
use super::swapchain::{self, Presented, Swapchain};
use super::ViewArgs;

type Failure = Box<dyn std::error::Error>;

struct Live {
    // Dropped in this order after `Swapchain::destroy`: the engine and device, then the window.
    swapchain: Swapchain,
    gpu: Gpu,
    window: Window,
}

struct App {
    args: ViewArgs,
    scene: Scene,
    settings: RenderSettings,
    camera: Camera,
    focus: f32,
    autofocus: bool,
    progressive: Progressive,
    mouse: Mouse,
    script: Option<Script>,
    live: Option<Live>,
    device_name: String,
    frame: u64,
    started: Instant,
    /// When the accumulation last started again.
    restarted: Instant,
    last_present: Option<Instant>,
    fps: f64,
    help: bool,
    minimized: bool,
    quit: bool,
    cursor: (f32, f32),
    note: String,
    pending_restart: Vec<String>,
    /// What the window shows now: the presented bytes read back, or the frame they came from.
    shown: Option<Shown>,
    /// Something changed since the last present (input, a resize): present even when converged.
    dirty: bool,
    saves: u32,
    /// For the summary at exit: frames presented, lens samples rendered, seconds in `render`.
    presented: u64,
    samples_rendered: u64,
    render_seconds: f64,
    validation_messages: usize,
    error: Option<String>,
}

pub fn run(args: ViewArgs) -> Result<ExitCode, Failure> {
    let scene_path = args.scene.clone().unwrap_or_else(crate::default_scene);
    let scene = scene::file::load_scene(&scene_path)?;
    let settings = RenderSettings {
        width: args.size.0,
        height: args.size.1,
        lens_samples: args.spp,
        tracer: args.tracer.into(),
        seed: args.seed,
        all_diffuse: args.all_diffuse,
        glass: args.glass.into(),
        bounces: args.bounces,
        ..RenderSettings::default()
    };
    settings.validate()?;
    let script = args.script.as_deref().map(script::load).transpose()?;
    args.present.parse::<swapchain::Path>()?;
    let event_loop = EventLoop::new().map_err(|e| format!("cannot open a window (is DISPLAY set to a running X server?): {e}"))?;
    event_loop.set_control_flow(ControlFlow::Poll);
    let mut app = App {
        camera: scene.camera,
        focus: 1.0,
        autofocus: false,
        progressive: Progressive::new(args.spp, args.target_ms, args.batch),
        mouse: Mouse::default(),
        script,
        live: None,
        device_name: String::new(),
        frame: 0,
        started: Instant::now(),
        restarted: Instant::now(),
        last_present: None,
        fps: 0.0,
        help: false,
        minimized: false,
        quit: false,
        cursor: (0.0, 0.0),
        note: String::new(),
        pending_restart: Vec::new(),
        shown: None,
        dirty: true,
        saves: 0,
        presented: 0,
        samples_rendered: 0,
        render_seconds: 0.0,
        validation_messages: 0,
        error: None,
        args,
        scene,
        settings,
    };
    event_loop.run_app(&mut app)?;
    if let Some(e) = app.error {
        return Err(e.into());
    }
    if app.validation_messages > 0 {
        return Err(format!("the validation layer reported {} message(s)", app.validation_messages).into());
    }
    Ok(ExitCode::SUCCESS)
}

impl App {
    fn start(&mut self, el: &ActiveEventLoop) -> Result<(), Failure> {
        let attrs = Window::default_attributes()
            .with_title("dofray view")
            .with_inner_size(PhysicalSize::new(self.args.size.0, self.args.size.1));
        let window = el.create_window(attrs)?;
        let mut gpu = Gpu::new(&window, self.args.validate, self.args.device.as_deref())?;
        self.device_name = gpu.engine().device_info().name.clone();
        println!("device: {}", self.device_name);
        gpu.engine().set_scene(&self.scene)?;
        // The scene's focus, resolved as `render` resolves it at the window's size.
        self.focus = match self.scene.camera.focus {
            Focus::Distance(d) => d,
            Focus::Pixel { x, y } => gpu.engine().depth_at_pixel(&self.scene.camera, self.settings.width, self.settings.height, x, y)?,
        };
        let size = window.inner_size();
        let path: swapchain::Path = self.args.present.parse()?;
        let swapchain = Swapchain::new(&gpu, (size.width, size.height), path)?;
        self.live = Some(Live { swapchain, gpu, window });
        Ok(())
    }

    fn restart(&mut self, reason: impl Into<String>) {
        let reason = reason.into();
        if !self.pending_restart.contains(&reason) {
            self.pending_restart.push(reason);
        }
    }

    fn refocus_centre(&mut self) {
        let (w, h) = (self.settings.width, self.settings.height);
        self.focus_at(w as f32 * 0.5, h as f32 * 0.5, "autofocus");
    }

    /// Focus on the surface seen through window pixel (x, y); the sky keeps the focus.
    fn focus_at(&mut self, x: f32, y: f32, what: &str) {
        let Some(live) = self.live.as_mut() else { return };
        let (w, h) = (self.settings.width, self.settings.height);
        match live.gpu.engine().depth_at_pixel(&self.camera, w, h, x, y) {
            Ok(d) => {
                self.focus = d;
                self.note = format!("{what}: ({x}, {y}) at {d:.3} m");
                println!("focus: {what} at ({x}, {y}) depth {d:?}");
                self.restart("focus");
            }
            Err(_) => {
                self.note = format!("{what}: ({x}, {y}) sees the sky; focus kept at {:.3} m", self.focus);
                println!("focus: {what} at ({x}, {y}) sees no surface; kept {:?}", self.focus);
            }
        }
    }

    fn input(&mut self, input: Input) -> Result<(), Failure> {
        self.dirty = true;
        match input {
            Input::Press { .. } | Input::Move { .. } | Input::Release { .. } | Input::Wheel(_) => {
                if let Input::Move { x, y } = input {
                    self.cursor = (x, y);
                }
                match self.mouse.handle(&input, &mut self.camera, self.focus, self.settings.height) {
                    Some(Gesture::Click(x, y)) => self.focus_at(x, y, "click"),
                    Some(Gesture::Moved) => {
                        self.restart("camera");
                        if self.autofocus {
                            self.refocus_centre();
                        }
                    }
                    None => {}
                }
            }
            Input::Key(k) => match controls::action(&k) {
                Some(a @ (Action::ApertureHalve | Action::ApertureDouble)) => {
                    controls::scale_aperture(&mut self.camera.aperture, if a == Action::ApertureHalve { 0.5 } else { 2.0 });
                    self.restart("aperture");
                }
                Some(Action::Autofocus) => {
                    self.autofocus = !self.autofocus;
                    if self.autofocus {
                        self.refocus_centre();
                    }
                }
                Some(Action::Tracer) => {
                    self.settings.tracer = if self.settings.tracer == Tracer::Reference { Tracer::Layered } else { Tracer::Reference };
                    self.restart(format!("tracer {}", readout::tracer_name(self.settings.tracer)));
                }
                Some(Action::Glass) => {
                    self.settings.glass = if self.settings.glass == Glass::Refract { Glass::Fresnel } else { Glass::Refract };
                    self.restart(format!("glass {}", self.settings.glass.name()));
                }
                Some(Action::Diffuse) => {
                    self.settings.all_diffuse = !self.settings.all_diffuse;
                    self.restart(format!("all-diffuse {}", if self.settings.all_diffuse { "on" } else { "off" }));
                }
                Some(Action::Save) => self.save()?,
                Some(Action::Help) => self.help = !self.help,
                Some(Action::Quit) => self.quit = true,
                None => {}
            },
            Input::Resize(w, h) => {
                if let Some(live) = &self.live {
                    let _ = live.window.request_inner_size(PhysicalSize::new(w, h));
                }
            }
            Input::Minimize => {
                if let Some(live) = &self.live {
                    live.window.set_minimized(true);
                }
                // Without a window manager (Xvfb) nothing iconifies the window: the viewer stops
                // rendering and presenting all the same, as for a zero extent.
                self.minimized = true;
                println!("minimized");
            }
            Input::Restore => {
                if let Some(live) = &self.live {
                    live.window.set_minimized(false);
                }
                self.minimized = false;
                println!("restored");
            }
            Input::Screenshot(p) => self.screenshot(&p)?,
        }
        Ok(())
    }

    fn save(&mut self) -> Result<(), Failure> {
        let Some(img) = self.progressive.image() else { return Ok(()) };
        std::fs::create_dir_all(&self.args.save_dir)?;
        let exr = self.args.save_dir.join(format!("view-{}.exr", self.saves));
        self.saves += 1;
        image_io::write_exr_image(&exr, &img)?;
        image_io::write_png(&exr.with_extension("png"), &img)?;
        self.note = format!("saved {} ({} samples)", exr.display(), self.progressive.done);
        println!("saved: {} and .png ({} samples)", exr.display(), self.progressive.done);
        Ok(())
    }

    /// What the window shows to `path` (PNG) and the linear accumulation beside it (.exr).
    fn screenshot(&mut self, path: &Path) -> Result<(), Failure> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        match &self.shown {
            None => return Err("screenshot: nothing has been shown yet".into()),
            Some(Shown::Bytes(w, h, rgb)) => image_io::write_png_rgb8(path, *w, *h, rgb)?,
            Some(Shown::Frame(c)) => image_io::write_png_rgb8(path, c.width, c.height, &c.rgb8())?,
        }
        if let Some(img) = self.progressive.image() {
            image_io::write_exr_image(&path.with_extension("exr"), &img)?;
        }
        println!("screenshot: {} ({} samples)", path.display(), self.progressive.done);
        Ok(())
    }

    /// One turn of the loop: due events, a batch, a present.
    fn step(&mut self, el: &ActiveEventLoop) -> Result<(), Failure> {
        let ms = self.started.elapsed().as_secs_f64() * 1e3;
        if let Some(s) = self.script.as_mut() {
            for input in s.due(self.frame, ms) {
                self.input(input)?;
            }
        }
        let ended = self.quit
            || self.args.frames.is_some_and(|f| self.frame >= f)
            || self.args.exit_after.is_some_and(|s| ms >= s * 1e3);
        if ended {
            if let Some(p) = self.args.screenshot.clone() {
                self.screenshot(&p)?;
            }
            let secs = ms / 1e3;
            let pixels = self.settings.width as f64 * self.settings.height as f64;
            println!(
                "summary: {} frames presented in {secs:.2} s ({:.2} fps); {} lens samples a pixel rendered in {:.2} s of batches ({:.2} spp/s, {:.2} M lens rays/s) at {}x{}",
                self.presented,
                self.presented as f64 / secs.max(1e-9),
                self.samples_rendered,
                self.render_seconds,
                self.samples_rendered as f64 / self.render_seconds.max(1e-9),
                self.samples_rendered as f64 * pixels / self.render_seconds.max(1e-9) / 1e6,
                self.settings.width,
                self.settings.height
            );
            el.exit();
            return Ok(());
        }
        self.frame += 1;
        let extent = self.live.as_ref().expect("started").swapchain.extent;
        if self.minimized || extent.width == 0 || extent.height == 0 {
            std::thread::sleep(Duration::from_millis(20));
            return Ok(());
        }
        if (extent.width, extent.height) != (self.settings.width, self.settings.height) {
            self.settings.width = extent.width;
            self.settings.height = extent.height;
            self.restart(format!("size {}x{}", extent.width, extent.height));
        }
        if !self.pending_restart.is_empty() {
            let reasons = std::mem::take(&mut self.pending_restart);
            self.progressive.restart(&reasons.join(", "));
            self.restarted = Instant::now();
            println!("{}", readout::status_line(&self.progressive));
        }
        let live = self.live.as_mut().expect("started");
        let rendered = self.progressive.next_range().is_some();
        if let Some(range) = self.progressive.next_range() {
            let mut settings = self.settings.clone();
            settings.lens_sample_range = Some(range);
            let camera = Camera { focus: Focus::Distance(self.focus), ..self.camera };
            let frame = live.gpu.engine().render(&camera, &settings, None)?;
            self.samples_rendered += (range.1 - range.0) as u64;
            self.render_seconds += frame.wall_seconds;
            self.progressive.finish(range, frame);
            if self.progressive.converged() {
                println!("converged: {} samples, {:.2} s after the restart", self.progressive.done, self.restarted.elapsed().as_secs_f64());
            }
        } else {
            std::thread::sleep(Duration::from_millis(15));
            // Converged and nothing new: the window keeps showing the last image.
            if !self.dirty {
                return Ok(());
            }
        }
        let composed = self.compose();
        // Screenshots save what was presented: read back where the path is compute (the copy
        // path's bytes are the host's own).
        let capture = live_uses_compute(&self.live) && (self.args.screenshot.is_some() || self.script.is_some());
        let live = self.live.as_mut().expect("started");
        let size = live.window.inner_size();
        let (presented, captured) = live.swapchain.present(&live.gpu, &composed, (size.width, size.height), capture)?;
        self.shown = Some(match captured {
            Some(rgb) => Shown::Bytes(composed.width, composed.height, rgb),
            None => Shown::Frame(composed),
        });
        match presented {
            Presented::Shown => {
                self.presented += 1;
                self.dirty = false;
                // Frames a second while refining: presents that came with a batch.
                let now = Instant::now();
                if let (Some(t), true) = (self.last_present, rendered) {
                    self.fps = 1.0 / now.duration_since(t).as_secs_f64().max(1e-6);
                }
                self.last_present = Some(now);
            }
            Presented::Recreated | Presented::Hidden => {}
        }
        self.validation_messages = live.gpu.validation_messages();
        Ok(())
    }

    /// The accumulation's mean at the swapchain's extent, with the readout's mask over it.
    fn compose(&self) -> Composed {
        let live = self.live.as_ref().expect("started");
        let (w, h) = (live.swapchain.extent.width as usize, live.swapchain.extent.height as usize);
        let mut composed = Composed::new(w as u32, h as u32);
        if let Some(img) = self.progressive.image() {
            composed.put_image(img.width, img.height, &img.pixels);
        }
        if !self.args.no_readout {
            let view = readout::View {
                progressive: &self.progressive,
                focus: self.focus,
                aperture: self.camera.aperture,
                autofocus: self.autofocus,
                tracer: self.settings.tracer,
                glass: self.settings.glass,
                all_diffuse: self.settings.all_diffuse,
                device: &self.device_name,
                fps: self.fps,
                note: &self.note,
            };
            let mut lines = readout::lines(&view);
            if self.help {
                lines.push(String::new());
                lines.extend(super::BINDINGS.iter().map(|(k, what)| format!("{k:<11} {what}")));
            } else {
                lines.push("H: keys".into());
            }
            super::font::draw_lines(&mut composed.mask, w, h, 4, 4, &lines);
        }
        composed
    }

    fn teardown(&mut self) {
        if let Some(mut live) = self.live.take() {
            // Counted after the teardown too: a leak is reported when the device goes.
            let log = live.gpu.log.clone();
            live.swapchain.destroy(&live.gpu);
            let Live { gpu, window, .. } = live;
            drop(gpu);
            let messages = log.lock().map(|l| l.clone()).unwrap_or_default();
            for m in &messages {
                eprintln!("validation: {m}");
            }
            self.validation_messages = messages.len();
            drop(window);
        }
    }

    fn fail(&mut self, el: &ActiveEventLoop, e: Failure) {
        if self.error.is_none() {
            self.error = Some(e.to_string());
        }
        el.exit();
    }
}

/// What a screenshot saves.
enum Shown {
    /// The presented image, read back (compute path): 8-bit RGB.
    Bytes(u32, u32, Vec<u8>),
    /// The frame the copy path presented (its bytes are `Composed::rgb8`).
    Frame(Composed),
}

fn live_uses_compute(live: &Option<Live>) -> bool {
    live.as_ref().is_some_and(|l| l.swapchain.uses_compute)
}

impl ApplicationHandler for App {
    fn resumed(&mut self, el: &ActiveEventLoop) {
        if self.live.is_none() && self.error.is_none() {
            if let Err(e) = self.start(el) {
                self.fail(el, e);
            }
        }
    }

    fn window_event(&mut self, el: &ActiveEventLoop, _id: WindowId, event: WindowEvent) {
        let input = match event {
            WindowEvent::CloseRequested => {
                self.quit = true;
                None
            }
            WindowEvent::Resized(size) => {
                let mut failed = None;
                self.dirty = true;
                if let Some(live) = self.live.as_mut() {
                    failed = live.swapchain.recreate(&live.gpu, (size.width, size.height)).err();
                    println!("resized: {}x{}", live.swapchain.extent.width, live.swapchain.extent.height);
                }
                if let Some(e) = failed {
                    self.fail(el, e.into());
                }
                None
            }
            WindowEvent::CursorMoved { position, .. } => Some(Input::Move { x: position.x as f32, y: position.y as f32 }),
            WindowEvent::MouseInput { state, button, .. } => {
                let right = match button {
                    MouseButton::Left => false,
                    MouseButton::Right => true,
                    _ => return,
                };
                let (x, y) = self.cursor;
                Some(if state == ElementState::Pressed { Input::Press { right, x, y } } else { Input::Release { right, x, y } })
            }
            WindowEvent::MouseWheel { delta, .. } => Some(Input::Wheel(match delta {
                MouseScrollDelta::LineDelta(_, y) => y,
                MouseScrollDelta::PixelDelta(p) => p.y as f32 / 50.0,
            })),
            WindowEvent::KeyboardInput { event, .. } if event.state == ElementState::Pressed && !event.repeat => match event.logical_key {
                Key::Character(s) => Some(Input::Key(s.to_string())),
                Key::Named(NamedKey::Escape) => Some(Input::Key("escape".into())),
                _ => None,
            },
            _ => None,
        };
        if let Some(i) = input {
            if let Err(e) = self.input(i) {
                self.fail(el, e);
            }
        }
    }

    fn about_to_wait(&mut self, el: &ActiveEventLoop) {
        if self.live.is_none() || self.error.is_some() {
            return;
        }
        if let Err(e) = self.step(el) {
            self.fail(el, e);
        }
    }

    fn exiting(&mut self, _el: &ActiveEventLoop) {
        self.teardown();
    }
}
