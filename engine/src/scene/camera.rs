//! The thin-lens camera (pbrt-v4 / Mitsuba 3 conventions; engine/ARCHITECTURE.md, "Conventions").

use glam::Vec3;

/// Size of the lens opening.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Aperture {
    /// Lens radius in metres (0 = pinhole).
    Radius(f32),
    /// Photographic f-number N and focal length f (metres): radius = f / (2 N).
    FNumber {
        /// The f-number N (focal length over the opening's diameter).
        f_number: f32,
        /// Focal length f, metres.
        focal_length: f32,
    },
}

impl Aperture {
    /// The lens radius, metres.
    pub fn radius(&self) -> f32 {
        match *self {
            Aperture::Radius(r) => r,
            Aperture::FNumber { f_number, focal_length } => focal_length / (2.0 * f_number),
        }
    }
}

/// Where the focal plane lies.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Focus {
    /// Distance along the view axis, metres.
    Distance(f32),
    /// Autofocus: the view-axis depth of the surface that the pinhole ray through this pixel
    /// (in pixels of the output image, origin top-left, may be fractional) meets.
    Pixel {
        /// Column, pixels from the left edge.
        x: f32,
        /// Row, pixels from the top edge.
        y: f32,
    },
}

/// A thin-lens camera: a pinhole's position, orientation and field of view, with the lens's
/// aperture and focus.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Centre of the lens, world space (metres).
    pub position: Vec3,
    /// Unit view direction (the camera's -Z).
    pub forward: Vec3,
    /// Unit up vector, orthogonal to `forward`.
    pub up: Vec3,
    /// Vertical field of view, radians.
    pub yfov: f32,
    /// Size of the lens opening.
    pub aperture: Aperture,
    /// Where the focal plane lies.
    pub focus: Focus,
}

impl Camera {
    /// A pinhole camera at `position` looking at `target`, `up` giving the roll, focused at the
    /// target's distance.
    pub fn look_at(position: Vec3, target: Vec3, up: Vec3, yfov: f32) -> Self {
        let forward = (target - position).normalize();
        let right = forward.cross(up).normalize();
        Camera {
            position,
            forward,
            up: right.cross(forward),
            yfov,
            aperture: Aperture::Radius(0.0),
            focus: Focus::Distance((target - position).length()),
        }
    }

    /// Unit right vector (`forward` x `up`).
    pub fn right(&self) -> Vec3 {
        self.forward.cross(self.up).normalize()
    }
}
