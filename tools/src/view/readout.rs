//! The on-screen readout's text: samples so far and target, the last batch's frame time and
//! per-pass GPU times, focus and aperture, tracer and glass mode, device, and what restarted the
//! accumulation last. Place: the app prints its first line on every restart and `font` draws it.

use dofray_engine::scene::camera::Aperture;
use dofray_engine::{Glass, Tracer};

use super::progressive::Progressive;

pub struct View<'a> {
    pub progressive: &'a Progressive,
    pub focus: f32,
    pub aperture: Aperture,
    pub autofocus: bool,
    pub tracer: Tracer,
    pub glass: Glass,
    pub all_diffuse: bool,
    pub device: &'a str,
    pub fps: f64,
    pub note: &'a str,
}

pub fn tracer_name(t: Tracer) -> &'static str {
    match t {
        Tracer::Reference => "reference",
        Tracer::Layered => "layered",
    }
}

/// The first line: samples and what restarted them.
pub fn status_line(p: &Progressive) -> String {
    format!("samples {}/{}{}  (restarted: {})", p.done, p.target, if p.converged() { " done" } else { "" }, p.restart_reason)
}

pub fn lines(v: &View) -> Vec<String> {
    let p = v.progressive;
    let mut out = vec![status_line(p)];
    match &p.last_batch {
        Some((n, ms, passes)) => {
            let rate = *n as f64 / (ms / 1e3);
            out.push(format!("batch {n} spp in {ms:.1} ms ({rate:.1} spp/s)  {:.1} fps", v.fps));
            let top: Vec<String> = passes.iter().take(3).map(|(name, ms)| format!("{name} {ms:.1}")).collect();
            out.push(format!("gpu ms: {}", top.join(", ")));
        }
        None => out.push("batch -".into()),
    }
    let aperture = match v.aperture {
        Aperture::Radius(r) => format!("radius {:.4} m", r),
        Aperture::FNumber { f_number, focal_length } => format!("f/{f_number:.2} ({:.1} mm)", focal_length * 1e3),
    };
    out.push(format!("focus {:.3} m{}  aperture {aperture}", v.focus, if v.autofocus { " (auto)" } else { "" }));
    out.push(format!(
        "tracer {}  glass {}{}  device {}",
        tracer_name(v.tracer),
        v.glass.name(),
        if v.all_diffuse { "  all-diffuse" } else { "" },
        v.device
    ));
    if p.nonfinite_samples() > 0 {
        out.push(format!("{} lens samples had non-finite radiance (counted black)", p.nonfinite_samples()));
    }
    if !v.note.is_empty() {
        out.push(v.note.to_string());
    }
    out
}
