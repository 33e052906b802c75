//! A renderer-independent description of what to draw for a state: shapes in 2-D world
//! coordinates (metres, y up), with colours and labels as plain data. The experiments crate turns
//! it into Rerun primitives; nothing here depends on a renderer.

use serde::{Deserialize, Serialize};

/// An RGBA colour, 8 bits per channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Color(pub [u8; 4]);

impl Color {
    /// Opaque colour from red, green, blue.
    pub const fn rgb(r: u8, g: u8, b: u8) -> Self {
        Self([r, g, b, 255])
    }
}

/// One shape. `label` names the part ("cart", "pole", "target", ...), so a viewer can give each
/// part its own entity path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Shape {
    /// A line segment of the given stroke width.
    Line {
        /// Start point.
        from: [f64; 2],
        /// End point.
        to: [f64; 2],
        /// Stroke width (world units).
        width: f64,
        /// Colour.
        color: Color,
        /// Part name.
        label: String,
    },
    /// A rectangle rotated by `angle` (radians, counter-clockwise) about its centre.
    Rect {
        /// Centre.
        center: [f64; 2],
        /// Half extents along the rectangle's own axes.
        half_size: [f64; 2],
        /// Rotation (radians, counter-clockwise).
        angle: f64,
        /// Colour.
        color: Color,
        /// Part name.
        label: String,
    },
    /// A circle (filled disc).
    Circle {
        /// Centre.
        center: [f64; 2],
        /// Radius.
        radius: f64,
        /// Colour.
        color: Color,
        /// Part name.
        label: String,
    },
    /// An open polyline (e.g. mountain car's hill).
    Polyline {
        /// The vertices in order.
        points: Vec<[f64; 2]>,
        /// Stroke width (world units).
        width: f64,
        /// Colour.
        color: Color,
        /// Part name.
        label: String,
    },
}

/// Everything to draw for one state, plus the world rectangle worth showing.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Drawing {
    /// Shapes, back to front.
    pub shapes: Vec<Shape>,
    /// Lower-left corner of the region to show.
    pub view_min: [f64; 2],
    /// Upper-right corner of the region to show.
    pub view_max: [f64; 2],
}

impl Drawing {
    /// An empty drawing showing the rectangle `view_min..view_max`.
    pub fn new(view_min: [f64; 2], view_max: [f64; 2]) -> Self {
        Self {
            shapes: Vec::new(),
            view_min,
            view_max,
        }
    }

    /// Adds a line segment.
    pub fn line(&mut self, label: &str, from: [f64; 2], to: [f64; 2], width: f64, color: Color) {
        self.shapes.push(Shape::Line {
            from,
            to,
            width,
            color,
            label: label.into(),
        });
    }

    /// Adds a rotated rectangle.
    pub fn rect(
        &mut self,
        label: &str,
        center: [f64; 2],
        half_size: [f64; 2],
        angle: f64,
        color: Color,
    ) {
        self.shapes.push(Shape::Rect {
            center,
            half_size,
            angle,
            color,
            label: label.into(),
        });
    }

    /// Adds a circle.
    pub fn circle(&mut self, label: &str, center: [f64; 2], radius: f64, color: Color) {
        self.shapes.push(Shape::Circle {
            center,
            radius,
            color,
            label: label.into(),
        });
    }

    /// Adds a polyline.
    pub fn polyline(&mut self, label: &str, points: Vec<[f64; 2]>, width: f64, color: Color) {
        self.shapes.push(Shape::Polyline {
            points,
            width,
            color,
            label: label.into(),
        });
    }
}
