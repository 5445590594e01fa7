//! The two image types of the pipeline: one-channel masks and RGB views, row-major `u8`.

/// A one-channel 8-bit image (masks: 0 / 255).
#[derive(Clone, PartialEq, Eq)]
pub struct Gray {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl std::fmt::Debug for Gray {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Gray({}x{}, {} set)",
            self.width,
            self.height,
            self.count_nonzero()
        )
    }
}

impl Gray {
    pub fn new(width: usize, height: usize) -> Self {
        Gray {
            width,
            height,
            data: vec![0; width * height],
        }
    }

    #[inline]
    pub fn get(&self, x: usize, y: usize) -> u8 {
        self.data[y * self.width + x]
    }

    #[inline]
    pub fn set(&mut self, x: usize, y: usize, v: u8) {
        self.data[y * self.width + x] = v;
    }

    /// Sets `x1..=x2` of row `y`.
    pub fn hline(&mut self, y: usize, x1: usize, x2: usize, v: u8) {
        let row = y * self.width;
        self.data[row + x1..=row + x2].fill(v);
    }

    pub fn count_nonzero(&self) -> usize {
        self.data.iter().filter(|&&v| v != 0).count()
    }

    /// The maximal runs of non-zero pixels, `[row, x_start, x_end]` (inclusive), row by row.
    pub fn spans(&self) -> Vec<[usize; 3]> {
        let mut out = Vec::new();
        for y in 0..self.height {
            let row = &self.data[y * self.width..(y + 1) * self.width];
            let mut x = 0;
            while x < self.width {
                if row[x] != 0 {
                    let start = x;
                    while x + 1 < self.width && row[x + 1] != 0 {
                        x += 1;
                    }
                    out.push([y, start, x]);
                }
                x += 1;
            }
        }
        out
    }
}

/// An RGB 8-bit image.
#[derive(Clone, PartialEq, Eq)]
pub struct Rgb {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl std::fmt::Debug for Rgb {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Rgb({}x{})", self.width, self.height)
    }
}

impl Rgb {
    pub fn new(width: usize, height: usize) -> Self {
        Rgb {
            width,
            height,
            data: vec![0; width * height * 3],
        }
    }

    #[inline]
    pub fn pixel(&self, x: usize, y: usize) -> [u8; 3] {
        let i = (y * self.width + x) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    #[inline]
    pub fn put(&mut self, x: usize, y: usize, p: [u8; 3]) {
        let i = (y * self.width + x) * 3;
        self.data[i..i + 3].copy_from_slice(&p);
    }

    /// OpenCV's `cvtColor(BGR2GRAY)` on RGB data: `(R·4899 + G·9617 + B·1868 + 2^13) >> 14`
    /// (its fixed-point BT.601 weights, RGB order here).
    pub fn to_gray(&self) -> Gray {
        let mut g = Gray::new(self.width, self.height);
        for (o, p) in g.data.iter_mut().zip(self.data.chunks_exact(3)) {
            let v = p[0] as u32 * 4899 + p[1] as u32 * 9617 + p[2] as u32 * 1868;
            *o = ((v + (1 << 13)) >> 14) as u8;
        }
        g
    }
}
