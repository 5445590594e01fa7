//! The ViT input of the released feature scripts: Pillow's bicubic resize of the 640 × 480 view
//! to 330 × 248 (torchvision `Resize(248)` on a PIL image), `CenterCrop(224)` (top 12, left 53),
//! `ToTensor` + `Normalize(0.5, 0.5)`
//! (<https://github.com/honghd16/ObstructedVLN/blob/93a593c/VLN-DUET/preprocess/compute_feature.py>
//! with timm's `create_transform(**resolve_data_config({}, model))`). The resize is a port of
//! Pillow's `ImagingResample` (`src/libImaging/Resample.c`: separable, horizontal pass first into
//! 8-bit, bicubic a = −0.5 with the support scaled by the downscale factor, coefficients
//! normalised and rounded to 22-bit fixed point), so the bytes equal Pillow's.

use crate::image::Rgb;

const PRECISION_BITS: u32 = 32 - 8 - 2;

fn bicubic(x: f64) -> f64 {
    let a = -0.5;
    let x = x.abs();
    if x < 1.0 {
        ((a + 2.0) * x - (a + 3.0)) * x * x + 1.0
    } else if x < 2.0 {
        (((x - 5.0) * x + 8.0) * x - 4.0) * a
    } else {
        0.0
    }
}

/// `precompute_coeffs` + `normalize_coeffs_8bpc`: per output index the first input index, the
/// tap count and the fixed-point weights.
fn coefficients(in_size: usize, out_size: usize) -> Vec<(usize, Vec<i32>)> {
    let scale = in_size as f64 / out_size as f64;
    let filterscale = scale.max(1.0);
    let support = 2.0 * filterscale;
    (0..out_size)
        .map(|xx| {
            let center = (xx as f64 + 0.5) * scale;
            let ss = 1.0 / filterscale;
            let xmin = ((center - support + 0.5) as i64).max(0) as usize;
            let xmax = ((center + support + 0.5) as i64).min(in_size as i64) as usize - xmin;
            let w: Vec<f64> = (0..xmax)
                .map(|x| bicubic((x as f64 + xmin as f64 - center + 0.5) * ss))
                .collect();
            let total: f64 = w.iter().sum();
            let fixed = w
                .iter()
                .map(|&k| {
                    let k = if total != 0.0 { k / total } else { k };
                    let v = k * (1u64 << PRECISION_BITS) as f64;
                    if k < 0.0 {
                        (v - 0.5) as i32
                    } else {
                        (v + 0.5) as i32
                    }
                })
                .collect();
            (xmin, fixed)
        })
        .collect()
}

fn clip8(v: i64) -> u8 {
    if v >= (1i64 << PRECISION_BITS << 8) {
        255
    } else if v <= 0 {
        0
    } else {
        (v >> PRECISION_BITS) as u8
    }
}

/// `Image.resize((out_w, out_h), Image.BICUBIC)` of an RGB image, byte-exact.
pub fn resize_bicubic(img: &Rgb, out_w: usize, out_h: usize) -> Rgb {
    let horiz = coefficients(img.width, out_w);
    let vert = coefficients(img.height, out_h);
    // the rows the vertical pass reads
    let first = vert.first().map(|c| c.0).unwrap_or(0);
    let last = vert.last().map(|c| c.0 + c.1.len()).unwrap_or(0);
    let need_h = out_w != img.width;
    let tmp = if need_h {
        let mut t = Rgb::new(out_w, last - first);
        for y in first..last {
            for (xx, (xmin, k)) in horiz.iter().enumerate() {
                let mut ss = [1i64 << (PRECISION_BITS - 1); 3];
                for (x, &w) in k.iter().enumerate() {
                    let p = img.pixel(xmin + x, y);
                    for c in 0..3 {
                        ss[c] += p[c] as i64 * w as i64;
                    }
                }
                t.put(xx, y - first, ss.map(clip8));
            }
        }
        t
    } else {
        Rgb {
            width: img.width,
            height: last - first,
            data: img.data[first * img.width * 3..last * img.width * 3].to_vec(),
        }
    };
    if out_h == img.height {
        return tmp;
    }
    let mut out = Rgb::new(out_w, out_h);
    for (yy, (ymin, k)) in vert.iter().enumerate() {
        for x in 0..out_w {
            let mut ss = [1i64 << (PRECISION_BITS - 1); 3];
            for (y, &w) in k.iter().enumerate() {
                let p = tmp.pixel(x, ymin - first + y);
                for c in 0..3 {
                    ss[c] += p[c] as i64 * w as i64;
                }
            }
            out.put(x, yy, ss.map(clip8));
        }
    }
    out
}

/// Side of the crop the ViT sees.
pub const CROP: usize = 224;

/// The ViT-B/16 input of one view, CHW `3 × 224 × 224` floats: resize of the shorter side to 248
/// (`int(248 · long / short)` on the other), centre crop with torchvision's `round`, then
/// `(x / 255 − 0.5) / 0.5` in f32.
pub fn vit_input(img: &Rgb) -> Vec<f32> {
    let short = 248usize;
    let (w, h) = if img.width >= img.height {
        (short * img.width / img.height, short)
    } else {
        (short, short * img.height / img.width)
    };
    let resized = resize_bicubic(img, w, h);
    let top = ((h - CROP) as f64 / 2.0).round() as usize;
    let left = ((w - CROP) as f64 / 2.0).round() as usize;
    let mut out = Vec::with_capacity(3 * CROP * CROP);
    for c in 0..3 {
        for y in top..top + CROP {
            for x in left..left + CROP {
                let v = resized.pixel(x, y)[c] as f32;
                out.push((v / 255.0 - 0.5) / 0.5);
            }
        }
    }
    out
}
