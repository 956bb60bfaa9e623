//! Points taken by pressing the digitizer's button: each press (the button bits going from
//! none to some) is one touch, and the tip positions of all samples while it is held are
//! averaged (the arm is still while the operator holds the button; averaging takes the
//! encoder quantisation down).

use nalgebra::{Point3, Vector3};

/// One press.
#[derive(Debug, Clone, PartialEq)]
pub struct Touch {
    /// The mean tip position over the press, mm.
    pub point: Point3<f64>,
    /// Samples averaged.
    pub samples: usize,
    /// The RMS distance of those samples from the mean, mm: a large one means the stylus
    /// moved while the button was held.
    pub scatter_mm: f64,
    /// Index (in the input) of the press's last sample.
    pub last_index: usize,
}

/// Collects touches from samples `(buttons, tip)` in time order; samples without a tip
/// (no model yet) are `None` and skipped.
#[derive(Debug, Default)]
pub struct TouchCollector {
    held: Vec<Point3<f64>>,
    pressed: bool,
    last_index: usize,
    index: usize,
    done: Vec<Touch>,
}

impl TouchCollector {
    /// Feeds one sample.
    pub fn push(&mut self, buttons: u32, tip: Option<Point3<f64>>) {
        let down = buttons != 0;
        if down {
            if let Some(p) = tip {
                self.held.push(p);
                self.last_index = self.index;
            }
        } else if self.pressed {
            self.finish();
        }
        self.pressed = down;
        self.index += 1;
    }

    fn finish(&mut self) {
        if self.held.is_empty() {
            return;
        }
        let n = self.held.len() as f64;
        let mean = self.held.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n;
        let scatter = (self
            .held
            .iter()
            .map(|p| (p.coords - mean).norm_squared())
            .sum::<f64>()
            / n)
            .sqrt();
        self.done.push(Touch {
            point: Point3::from(mean),
            samples: self.held.len(),
            scatter_mm: scatter,
            last_index: self.last_index,
        });
        self.held.clear();
    }

    /// The touches completed so far.
    pub fn touches(&self) -> &[Touch] {
        &self.done
    }

    /// Ends the input: a press still held counts.
    pub fn finish_input(mut self) -> Vec<Touch> {
        if self.pressed {
            self.finish();
        }
        self.done
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_press_is_one_averaged_touch() {
        let mut c = TouchCollector::default();
        let p = |x: f64| Some(Point3::new(x, 0.0, 0.0));
        for (b, t) in [
            (0, p(9.0)),
            (1, p(1.0)),
            (1, p(3.0)),
            (0, p(9.0)),
            (0, None),
            (2, p(5.0)),
        ] {
            c.push(b, t);
        }
        assert_eq!(c.touches().len(), 1);
        let t = c.finish_input();
        assert_eq!(t.len(), 2);
        assert_eq!((t[0].point.x, t[0].samples, t[0].scatter_mm), (2.0, 2, 1.0));
        assert_eq!((t[1].point.x, t[1].last_index), (5.0, 5));
    }
}
