//! A figure's RGB buffer as a PNG file, encoded for speed.
//!
//! Data enters as a finished RGB buffer and leaves as a PNG file: every row
//! Paeth-filtered, compressed by `fdeflate` (the `png` crate's fast
//! compression), the header and chunks written by the `png` crate. The file
//! is byte for byte what the `png` crate writes with `FilterType::Paeth` and
//! `Compression::Fast` (`the_file_is_the_png_crates_paeth_fast_file`); what
//! is faster is the filter. A figure is mostly background, and wherever a run
//! of bytes and the three before it equal the row above, the Paeth
//! difference is zero (`b = c`, `a` = the byte above-left, so the predictor
//! is the byte above), so such runs, a chunk at a time, are written as zeros
//! without the predictor (the filter had been half of the encoding's
//! instructions). One filter for every row: the encoder's adaptive choice
//! tried all five on every row (a third of `driveline sim`'s instructions at
//! the time) for files of the same size, and `Sub` or `Up` alone give files
//! two to three times as large.

use std::io::Write as _;
use std::path::Path;

/// Bytes per pixel (RGB, 8 bits).
const BPP: usize = 3;
/// Bytes the filter looks at together.
const CHUNK: usize = 32;

/// Writes `rgb` (`size` px, row by row) to `path` as an RGB PNG.
pub(crate) fn write_png(path: &Path, size: (u32, u32), rgb: &[u8]) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let zlib = compress(size, rgb).map_err(|e| err(&e))?;
    let file = std::fs::File::create(path).map_err(|e| err(&e))?;
    let mut out = std::io::BufWriter::new(file);
    let mut enc = png::Encoder::new(&mut out, size.0, size.1);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().map_err(|e| err(&e))?;
    w.write_chunk(png::chunk::IDAT, &zlib)
        .map_err(|e| err(&e))?;
    w.finish().map_err(|e| err(&e))?;
    out.flush().map_err(|e| err(&e))
}

/// The zlib stream of `rgb`'s Paeth-filtered rows.
fn compress((w, h): (u32, u32), rgb: &[u8]) -> std::io::Result<Vec<u8>> {
    let stride = BPP * w as usize;
    let rows = h as usize;
    if rgb.len() != stride * rows {
        return Err(std::io::Error::other(format!(
            "an RGB buffer of {} bytes for {w}×{h} px",
            rgb.len()
        )));
    }
    let mut z = fdeflate::Compressor::new(Vec::with_capacity(rgb.len() / 16))?;
    let above = vec![0; stride];
    let mut line = vec![0; stride + 1];
    line[0] = png::FilterType::Paeth as u8;
    let mut prev = above.as_slice();
    for row in rgb.chunks_exact(stride.max(1)).take(rows) {
        paeth_row(prev, row, &mut line[1..]);
        z.write_data(&line)?;
        prev = row;
    }
    z.finish()
}

/// `out = cur − paeth(a, b, c)` for one row: `a` left, `b` above, `c` above-left.
fn paeth_row(prev: &[u8], cur: &[u8], out: &mut [u8]) {
    let n = cur.len();
    for i in 0..BPP.min(n) {
        out[i] = cur[i].wrapping_sub(paeth(0, prev[i], 0));
    }
    if n <= BPP {
        return;
    }
    // Fixed-size chunks of the four neighbour streams, as the png crate
    // lays them out, so that the predictor is computed on whole vectors.
    let mut outs = out[BPP..].chunks_exact_mut(CHUNK);
    let mut curs = cur[BPP..].chunks_exact(CHUNK);
    let mut lefts = cur[..n - BPP].chunks_exact(CHUNK);
    let mut ups = prev[BPP..].chunks_exact(CHUNK);
    let mut corners = prev[..n - BPP].chunks_exact(CHUNK);
    for ((((o, x), a), b), c) in (&mut outs)
        .zip(&mut curs)
        .zip(&mut lefts)
        .zip(&mut ups)
        .zip(&mut corners)
    {
        if x == b && a == c {
            // The predictor is the byte above, which is the byte.
            o.fill(0);
        } else {
            for k in 0..CHUNK {
                o[k] = x[k].wrapping_sub(paeth(a[k], b[k], c[k]));
            }
        }
    }
    let tail = outs
        .into_remainder()
        .iter_mut()
        .zip(curs.remainder())
        .zip(lefts.remainder())
        .zip(ups.remainder())
        .zip(corners.remainder());
    for ((((o, &x), &a), &b), &c) in tail {
        *o = x.wrapping_sub(paeth(a, b, c));
    }
}

/// The Paeth predictor of `a` (left), `b` (above), `c` (above-left) in
/// unsigned bytes (Versari's form for FPNGE, as the `png` crate has it).
#[inline(always)]
fn paeth(a: u8, b: u8, c: u8) -> u8 {
    let pa = b.max(c) - c.min(b);
    let pb = a.max(c) - c.min(a);
    // `c` outside [a, b]: pc exceeds both pa and pb and is not needed.
    let pc = if (a < c) == (c < b) {
        pa.max(pb) - pa.min(pb)
    } else {
        255
    };
    if pa <= pb && pa <= pc {
        a
    } else if pb <= pc {
        b
    } else {
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What the `png` crate writes for the same pixels with the same choices.
    fn png_crate_file(size: (u32, u32), rgb: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        let mut enc = png::Encoder::new(&mut out, size.0, size.1);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::Fast);
        enc.set_filter(png::FilterType::Paeth);
        enc.set_adaptive_filter(png::AdaptiveFilterType::NonAdaptive);
        let mut w = enc.write_header().expect("header");
        w.write_image_data(rgb).expect("data");
        w.finish().expect("finish");
        out
    }

    /// A PNG file's size and RGB pixels, by the `png` crate's decoder.
    fn decoded(path: &Path) -> ((u32, u32), Vec<u8>) {
        let file = std::fs::File::open(path).expect("open");
        let mut r = png::Decoder::new(file).read_info().expect("a PNG");
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).expect("a frame");
        assert_eq!(info.color_type, png::ColorType::Rgb);
        buf.truncate(info.buffer_size());
        ((info.width, info.height), buf)
    }

    #[test]
    fn the_file_is_the_png_crates_paeth_fast_file() {
        // A white figure with a grid, a noisy band and rows equal to the
        // one above, at a width that is not a whole number of chunks.
        let (w, h) = (203u32, 61u32);
        let mut rgb = vec![255u8; 3 * (w * h) as usize];
        let mut seed = 12345u32;
        for y in 0..h as usize {
            for x in 0..w as usize {
                let p = &mut rgb[3 * (y * w as usize + x)..][..3];
                if x % 40 == 7 || y % 20 == 3 {
                    p.copy_from_slice(&[205, 205, 205]);
                }
                if (25..35).contains(&y) {
                    seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    p.copy_from_slice(&seed.to_le_bytes()[..3]);
                }
            }
        }
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("f.png");
        write_png(&path, (w, h), &rgb).expect("written");
        assert!(std::fs::read(&path).expect("read") == png_crate_file((w, h), &rgb));
        assert_eq!(decoded(&path), ((w, h), rgb));
        // One pixel (which the png crate would store uncompressed), and a
        // buffer of the wrong size.
        write_png(&path, (1, 1), &[1, 2, 3]).expect("written");
        assert_eq!(decoded(&path), ((1, 1), vec![1, 2, 3]));
        assert!(write_png(&path, (2, 2), &[0; 3]).is_err());
    }
}
