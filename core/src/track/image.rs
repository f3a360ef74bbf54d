//! Grey images for tracking: conversion, Gaussian pyramids, bilinear sampling, gradients.

#[derive(Clone, Debug)]
pub struct Gray {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl Gray {
    pub fn new(width: usize, height: usize) -> Gray {
        Gray {
            width,
            height,
            data: vec![0.0; width * height],
        }
    }

    /// Luma (Rec. 601) of interleaved 8-bit RGB, in 0..1.
    pub fn from_rgb8(width: usize, height: usize, rgb: &[u8]) -> Gray {
        let data = rgb
            .chunks_exact(3)
            .map(|p| (0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32) / 255.0)
            .collect();
        Gray {
            width,
            height,
            data,
        }
    }

    #[inline]
    pub fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// Bilinear sample with clamped borders.
    #[inline]
    pub fn sample(&self, x: f32, y: f32) -> f32 {
        let xm = (self.width - 1) as f32;
        let ym = (self.height - 1) as f32;
        let (x, y) = (x.clamp(0.0, xm), y.clamp(0.0, ym));
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let top = self.at(x0, y0) * (1.0 - fx) + self.at(x1, y0) * fx;
        let bottom = self.at(x0, y1) * (1.0 - fx) + self.at(x1, y1) * fx;
        top * (1.0 - fy) + bottom * fy
    }

    /// Half-size image after a 5-tap binomial blur.
    pub fn downsample(&self) -> Gray {
        let k = [1.0, 4.0, 6.0, 4.0, 1.0].map(|v: f32| v / 16.0);
        let (w, h) = (self.width, self.height);
        let clampi = |v: isize, n: usize| v.clamp(0, n as isize - 1) as usize;
        let mut tmp = Gray::new(w, h);
        for y in 0..h {
            for x in 0..w {
                tmp.data[y * w + x] = (0..5)
                    .map(|i| k[i] * self.at(clampi(x as isize + i as isize - 2, w), y))
                    .sum();
            }
        }
        let (nw, nh) = (w.div_ceil(2), h.div_ceil(2));
        let mut out = Gray::new(nw, nh);
        for y in 0..nh {
            for x in 0..nw {
                out.data[y * nw + x] = (0..5)
                    .map(|i| k[i] * tmp.at(2 * x, clampi(2 * y as isize + i as isize - 2, h)))
                    .sum();
            }
        }
        out
    }

    /// Central-difference gradients (∂x, ∂y).
    pub fn gradients(&self) -> (Gray, Gray) {
        let (w, h) = (self.width, self.height);
        let mut gx = Gray::new(w, h);
        let mut gy = Gray::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let (xl, xr) = (x.saturating_sub(1), (x + 1).min(w - 1));
                let (yu, yd) = (y.saturating_sub(1), (y + 1).min(h - 1));
                gx.data[y * w + x] = (self.at(xr, y) - self.at(xl, y)) / (xr - xl).max(1) as f32;
                gy.data[y * w + x] = (self.at(x, yd) - self.at(x, yu)) / (yd - yu).max(1) as f32;
            }
        }
        (gx, gy)
    }
}

/// Gaussian pyramid, finest level first.
pub fn pyramid(img: &Gray, levels: usize) -> Vec<Gray> {
    let mut p = vec![img.clone()];
    while p.len() < levels && p.last().is_some_and(|l| l.width >= 32 && l.height >= 32) {
        let next = p.last().expect("non-empty").downsample();
        p.push(next);
    }
    p
}
