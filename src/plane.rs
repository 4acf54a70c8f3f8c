//! A single-channel f32 image, row-major: the data type every pipeline stage passes on.

/// One channel of `width × height` f32 samples, row-major (`data[y * width + x]`).
#[derive(Clone, Debug, PartialEq)]
pub struct Plane {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// The samples, row-major.
    pub data: Vec<f32>,
}

/// A rectangle of pixels: `[x, x + width) × [y, y + height)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rect {
    pub x: usize,
    pub y: usize,
    pub width: usize,
    pub height: usize,
}

impl Plane {
    /// A plane of zeros.
    pub fn new(width: usize, height: usize) -> Self {
        Self::filled(width, height, 0.0)
    }

    /// A plane with every sample `value`.
    pub fn filled(width: usize, height: usize, value: f32) -> Self {
        Plane {
            width,
            height,
            data: vec![value; width * height],
        }
    }

    /// A plane of `data`, row-major; its length must be `width × height`.
    pub fn from_vec(width: usize, height: usize, data: Vec<f32>) -> Self {
        assert_eq!(
            data.len(),
            width * height,
            "plane data length must be width*height"
        );
        Plane {
            width,
            height,
            data,
        }
    }

    /// A plane whose sample at (x, y) is `f(x, y)`.
    pub fn from_fn(width: usize, height: usize, mut f: impl FnMut(usize, usize) -> f32) -> Self {
        let mut data = Vec::with_capacity(width * height);
        for y in 0..height {
            for x in 0..width {
                data.push(f(x, y));
            }
        }
        Plane {
            width,
            height,
            data,
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// Whether the plane has no sample.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The sample at (x, y).
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// Set the sample at (x, y).
    #[inline]
    pub fn set(&mut self, x: usize, y: usize, v: f32) {
        self.data[y * self.width + x] = v;
    }

    /// Sample with symmetric (mirror) extension outside the plane: `… 2 1 0 | 0 1 2 … | n-1 n-2 …`.
    #[inline]
    pub fn get_mirror(&self, x: isize, y: isize) -> f32 {
        self.get(mirror_index(x, self.width), mirror_index(y, self.height))
    }

    /// Sample with the coordinates clamped to the plane.
    #[inline]
    pub fn get_clamped(&self, x: isize, y: isize) -> f32 {
        let cx = x.clamp(0, self.width as isize - 1) as usize;
        let cy = y.clamp(0, self.height as isize - 1) as usize;
        self.get(cx, cy)
    }

    /// Row `y`.
    pub fn row(&self, y: usize) -> &[f32] {
        &self.data[y * self.width..(y + 1) * self.width]
    }

    /// Row `y`, to write.
    pub fn row_mut(&mut self, y: usize) -> &mut [f32] {
        let w = self.width;
        &mut self.data[y * w..(y + 1) * w]
    }

    /// The sub-rectangle `[x0, x0+w) × [y0, y0+h)`, which must lie inside the plane.
    pub fn crop(&self, x0: usize, y0: usize, w: usize, h: usize) -> Plane {
        assert!(
            x0 + w <= self.width && y0 + h <= self.height,
            "crop outside the plane"
        );
        let mut data = Vec::with_capacity(w * h);
        for y in y0..y0 + h {
            data.extend_from_slice(&self.data[y * self.width + x0..y * self.width + x0 + w]);
        }
        Plane {
            width: w,
            height: h,
            data,
        }
    }

    /// [`Plane::crop`] to `r`.
    pub fn crop_rect(&self, r: Rect) -> Plane {
        self.crop(r.x, r.y, r.width, r.height)
    }

    /// Copy `src` into this plane with its top-left corner at `(x0, y0)`.
    pub fn paste(&mut self, src: &Plane, x0: usize, y0: usize) {
        assert!(x0 + src.width <= self.width && y0 + src.height <= self.height);
        for y in 0..src.height {
            let d = (y0 + y) * self.width + x0;
            self.data[d..d + src.width].copy_from_slice(src.row(y));
        }
    }

    /// A plane of `f` of every sample.
    pub fn map(&self, f: impl Fn(f32) -> f32) -> Plane {
        Plane {
            width: self.width,
            height: self.height,
            data: self.data.iter().map(|&v| f(v)).collect(),
        }
    }

    /// The smallest and largest sample (∞ and −∞ for an empty plane).
    pub fn min_max(&self) -> (f32, f32) {
        self.data
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
                (lo.min(v), hi.max(v))
            })
    }

    /// The mean of the samples (0 for an empty plane).
    pub fn mean(&self) -> f64 {
        if self.data.is_empty() {
            return 0.0;
        }
        self.data.iter().map(|&v| v as f64).sum::<f64>() / self.data.len() as f64
    }

    /// Whether `other` has this plane's width and height.
    pub fn same_size(&self, other: &Plane) -> bool {
        self.width == other.width && self.height == other.height
    }
}

/// Mirror an index into `[0, n)` (symmetric extension, edge sample repeated), for any offset.
#[inline]
pub fn mirror_index(i: isize, n: usize) -> usize {
    let n = n as isize;
    if n == 1 {
        return 0;
    }
    let period = 2 * n;
    let mut m = i.rem_euclid(period);
    if m >= n {
        m = period - 1 - m;
    }
    m as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mirror_is_symmetric_with_repeated_edge() {
        let got: Vec<usize> = (-3..8).map(|i| mirror_index(i, 5)).collect();
        assert_eq!(got, vec![2, 1, 0, 0, 1, 2, 3, 4, 4, 3, 2]);
        assert_eq!(mirror_index(-7, 1), 0);
    }

    #[test]
    fn crop_and_paste_round_trip() {
        let p = Plane::from_fn(7, 5, |x, y| (x + 10 * y) as f32);
        let c = p.crop(2, 1, 3, 2);
        assert_eq!(c.data, vec![12.0, 13.0, 14.0, 22.0, 23.0, 24.0]);
        let mut q = Plane::new(7, 5);
        q.paste(&c, 2, 1);
        assert_eq!(q.get(3, 2), 23.0);
    }
}
