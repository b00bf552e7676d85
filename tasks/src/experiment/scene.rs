//! A task's figure as data: panels of polylines, markers and labels, which the CLI draws
//! (PNG) without knowing the task.

use serde::{Deserialize, Serialize};

/// A figure: side-by-side panels, written as `<file>.png`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// The file stem, e.g. `arm`.
    pub file: String,
    /// Panels left to right.
    pub panels: Vec<Panel>,
}

/// One panel: axes with polylines, markers and text labels.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Panel {
    /// The caption.
    pub title: String,
    /// The x axis label.
    pub x_label: String,
    /// The y axis label.
    pub y_label: String,
    /// The x range; `None` fits the data.
    pub x_range: Option<[f64; 2]>,
    /// The y range; `None` fits the data.
    pub y_range: Option<[f64; 2]>,
    /// One unit is as long on both axes (a path in the plane); the shorter range grows to
    /// fill the panel.
    #[serde(default)]
    pub equal_axes: bool,
    /// Lines, drawn in order.
    pub lines: Vec<Polyline>,
    /// Markers, drawn after the lines.
    pub markers: Vec<Marker>,
    /// Text labels, drawn last.
    pub labels: Vec<Label>,
}

/// A colour: one of the figure palette's, or a grey level.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Color {
    /// The palette's i-th colour (the learning curves use the same palette).
    Palette(usize),
    /// Black mixed with white: 1 = black, 0 = white.
    Gray(f64),
}

/// A polyline through `points` (x, y).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Polyline {
    /// The vertices.
    pub points: Vec<[f64; 2]>,
    /// Its colour.
    pub color: Color,
    /// Stroke width in pixels.
    pub width: u32,
    /// Dashed instead of solid.
    pub dashed: bool,
    /// The legend entry, if any.
    pub legend: Option<String>,
}

impl Polyline {
    /// A solid line without a legend entry.
    pub fn new(points: Vec<[f64; 2]>, color: Color, width: u32) -> Self {
        Self {
            points,
            color,
            width,
            dashed: false,
            legend: None,
        }
    }

    /// Sets the legend entry.
    #[must_use]
    pub fn legend(mut self, legend: impl Into<String>) -> Self {
        self.legend = Some(legend.into());
        self
    }

    /// Draws it dashed.
    #[must_use]
    pub fn dashed(mut self) -> Self {
        self.dashed = true;
        self
    }
}

/// The shape of a [`Marker`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MarkerShape {
    /// A diagonal cross (e.g. the via-point).
    Cross,
    /// A filled circle.
    Circle,
}

/// A point marker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Marker {
    /// Where.
    pub at: [f64; 2],
    /// Its shape.
    pub shape: MarkerShape,
    /// Its colour.
    pub color: Color,
    /// Its size in pixels.
    pub size: u32,
    /// The legend entry, if any.
    pub legend: Option<String>,
}

/// A text label anchored at a point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Label {
    /// The anchor (the text's upper left corner).
    pub at: [f64; 2],
    /// The text.
    pub text: String,
}
