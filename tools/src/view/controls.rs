//! Input to changes of the view: mouse gestures (click, orbit, pan, dolly) move the camera,
//! keys name actions. Real window events and `--script` events become the same `Input` values,
//! so a scripted run takes exactly the path a person's does. Place: between winit and the app;
//! knows nothing of Vulkan.

use dofray_engine::scene::camera::{Aperture, Camera};
use glam::{Quat, Vec3};

#[derive(Clone, Debug, PartialEq)]
pub enum Input {
    Press { right: bool, x: f32, y: f32 },
    Move { x: f32, y: f32 },
    Release { right: bool, x: f32, y: f32 },
    Wheel(f32),
    Key(String),
    Resize(u32, u32),
    Minimize,
    Restore,
    Screenshot(std::path::PathBuf),
}

/// What a key asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Action {
    ApertureHalve,
    ApertureDouble,
    Autofocus,
    Tracer,
    Glass,
    Diffuse,
    Save,
    Help,
    Quit,
}

pub fn action(key: &str) -> Option<Action> {
    Some(match key.to_lowercase().as_str() {
        "[" => Action::ApertureHalve,
        "]" => Action::ApertureDouble,
        "f" => Action::Autofocus,
        "t" => Action::Tracer,
        "g" => Action::Glass,
        "d" => Action::Diffuse,
        "s" => Action::Save,
        "h" => Action::Help,
        "escape" | "esc" => Action::Quit,
        _ => return None,
    })
}

/// A finished mouse gesture.
pub enum Gesture {
    /// A left press and release within a few pixels: focus there.
    Click(f32, f32),
    /// The camera moved (orbit or pan during a drag, or the wheel).
    Moved,
}

/// The state of the mouse buttons between events.
#[derive(Default)]
pub struct Mouse {
    down: Option<(bool, f32, f32)>,
    last: (f32, f32),
    dragged: bool,
}

const CLICK_SLOP: f32 = 3.0;

impl Mouse {
    /// Feeds a mouse input; returns the gesture it completes or continues.
    pub fn handle(&mut self, input: &Input, camera: &mut Camera, pivot_distance: f32, height: u32) -> Option<Gesture> {
        match *input {
            Input::Press { right, x, y } => {
                self.down = Some((right, x, y));
                self.last = (x, y);
                self.dragged = false;
                None
            }
            Input::Move { x, y } => {
                let (right, x0, y0) = self.down?;
                if !self.dragged && (x - x0).abs().max((y - y0).abs()) <= CLICK_SLOP {
                    return None;
                }
                self.dragged = true;
                let (dx, dy) = (x - self.last.0, y - self.last.1);
                self.last = (x, y);
                if right {
                    pan(camera, dx, dy, pivot_distance, height);
                } else {
                    orbit(camera, dx, dy, pivot_distance);
                }
                Some(Gesture::Moved)
            }
            Input::Release { right, x, y } => {
                let moved = self.handle(&Input::Move { x, y }, camera, pivot_distance, height);
                let down = self.down.take();
                match (down, self.dragged) {
                    (Some((false, x0, y0)), false) if !right => Some(Gesture::Click(x0, y0)),
                    _ => moved,
                }
            }
            Input::Wheel(steps) => {
                dolly(camera, steps, pivot_distance);
                Some(Gesture::Moved)
            }
            _ => None,
        }
    }
}

/// Turns the camera around the point `distance` ahead of it: yaw about the world's up (+Y),
/// pitch about the camera's right; 0.3 degrees a pixel.
pub fn orbit(camera: &mut Camera, dx: f32, dy: f32, distance: f32) {
    let pivot = camera.position + camera.forward * distance;
    let yaw = Quat::from_axis_angle(Vec3::Y, -dx * 0.3f32.to_radians());
    let pitch = Quat::from_axis_angle(camera.right(), -dy * 0.3f32.to_radians());
    let q = yaw * pitch;
    let forward = (q * camera.forward).normalize();
    // Not over the pole: the up vector would flip.
    if forward.dot(Vec3::Y).abs() > 0.995 {
        return;
    }
    camera.forward = forward;
    let right = forward.cross(Vec3::Y).normalize();
    camera.up = right.cross(forward);
    camera.position = pivot - forward * distance;
}

/// Moves the camera in its image plane so that a point `distance` ahead follows the cursor.
pub fn pan(camera: &mut Camera, dx: f32, dy: f32, distance: f32, height: u32) {
    let metres_per_pixel = 2.0 * distance * (camera.yfov * 0.5).tan() / height.max(1) as f32;
    camera.position += (-dx * camera.right() + dy * camera.up) * metres_per_pixel;
}

/// A wheel step moves the camera a tenth of the way to the point `distance` ahead.
pub fn dolly(camera: &mut Camera, steps: f32, distance: f32) {
    camera.position += camera.forward * (steps * 0.1 * distance);
}

/// `[` and `]`: half and twice the lens radius (an f-number's steps, for an f-number lens);
/// from a pinhole, `]` opens to 5 mm.
pub fn scale_aperture(aperture: &mut Aperture, factor: f32) {
    *aperture = match *aperture {
        Aperture::Radius(r) if r == 0.0 && factor > 1.0 => Aperture::Radius(0.005),
        Aperture::Radius(r) => Aperture::Radius(r * factor),
        Aperture::FNumber { f_number, focal_length } => Aperture::FNumber { f_number: f_number / factor, focal_length },
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam() -> Camera {
        Camera::look_at(Vec3::new(0.0, 1.0, 5.0), Vec3::new(0.0, 1.0, 0.0), Vec3::Y, 0.8)
    }

    #[test]
    fn a_still_press_is_a_click_and_a_drag_orbits_about_the_pivot() {
        let mut c = cam();
        let mut m = Mouse::default();
        assert!(m.handle(&Input::Press { right: false, x: 10.0, y: 20.0 }, &mut c, 5.0, 100).is_none());
        assert!(matches!(m.handle(&Input::Release { right: false, x: 11.0, y: 20.0 }, &mut c, 5.0, 100), Some(Gesture::Click(x, y)) if x == 10.0 && y == 20.0));
        assert_eq!(c, cam());
        m.handle(&Input::Press { right: false, x: 10.0, y: 20.0 }, &mut c, 5.0, 100);
        m.handle(&Input::Move { x: 60.0, y: 20.0 }, &mut c, 5.0, 100);
        assert!(matches!(m.handle(&Input::Release { right: false, x: 60.0, y: 20.0 }, &mut c, 5.0, 100), Some(Gesture::Moved)));
        let pivot = c.position + c.forward * 5.0;
        assert!((pivot - Vec3::new(0.0, 1.0, 0.0)).length() < 1e-4, "{pivot}");
        assert!((c.position - cam().position).length() > 0.5);
    }

    #[test]
    fn aperture_keys_halve_and_double() {
        let mut a = Aperture::Radius(0.02);
        scale_aperture(&mut a, 0.5);
        assert_eq!(a, Aperture::Radius(0.01));
        scale_aperture(&mut a, 2.0);
        scale_aperture(&mut a, 2.0);
        assert_eq!(a, Aperture::Radius(0.04));
    }
}
