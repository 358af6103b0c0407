//! LZF decompression (liblzf's format), as the Point Cloud Library's `binary_compressed`
//! PCD files store their data.
//!
//! A stream is a sequence of chunks, each starting with a control byte `c`:
//!
//! - `c < 32`: a run of `c + 1` literal bytes follows;
//! - otherwise a back reference: length `c >> 5` (7 means "7 plus the next byte"), plus 2,
//!   and offset `((c & 31) << 8) + next byte + 1` back from the end of the output so far
//!   (the copy may overlap what it writes: a short pattern repeated).
//!
//! Hostile streams are refused, never followed: a run past the end of the input, a
//! reference before the start of the output, or more output than announced. The output
//! never grows past the announced size, and it is allocated as it grows (a small stream
//! announcing gigabytes fails after reading its few bytes, having allocated little).

use crate::error::{InputError, Result};

fn corrupt(msg: impl Into<String>) -> InputError {
    InputError::new("data", msg)
}

/// Decodes `src` into at most `size` bytes (the caller checks the length it expects).
pub fn decompress(src: &[u8], size: usize) -> Result<Vec<u8>> {
    // liblzf expands at most ~88 times (a 3-byte reference copies up to 264 bytes): no
    // valid stream needs more room than that to start with
    let mut out: Vec<u8> = Vec::with_capacity(size.min(src.len().saturating_mul(90)));
    let n = src.len();
    let mut i = 0usize;
    while i < n {
        let ctrl = src[i] as usize;
        i += 1;
        if ctrl < 32 {
            let len = ctrl + 1;
            if len > n - i {
                return Err(corrupt(format!(
                    "a literal run at byte {} goes past the end",
                    i - 1
                )));
            }
            if len > size - out.len() {
                return Err(corrupt(format!("more than the announced {size} bytes")));
            }
            out.extend_from_slice(&src[i..i + len]);
            i += len;
        } else {
            let mut len = ctrl >> 5;
            if len == 7 {
                if i >= n {
                    return Err(corrupt("a back reference is cut short"));
                }
                len += src[i] as usize;
                i += 1;
            }
            if i >= n {
                return Err(corrupt("a back reference is cut short"));
            }
            let back = ((ctrl & 0x1f) << 8) + src[i] as usize + 1;
            i += 1;
            len += 2;
            let o = out.len();
            if back > o {
                return Err(corrupt(format!(
                    "a back reference at byte {} points before the start",
                    i - 2
                )));
            }
            if len > size - o {
                return Err(corrupt(format!("more than the announced {size} bytes")));
            }
            let start = o - back;
            if back >= len {
                out.extend_from_within(start..start + len);
            } else {
                // overlapping: repeats the last `back` bytes
                for k in 0..len {
                    let b = out[start + k];
                    out.push(b);
                }
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn literals_and_references() {
        // "abc", 4 bytes from 3 back (overlapping), then 7 + 3 + 2 = 12 bytes from 3 back
        let s = [&[2u8][..], b"abc", &[2 << 5, 2], &[7 << 5, 3, 2]].concat();
        assert_eq!(
            decompress(&s, 100).unwrap(),
            b"abcabcabcabcabcabca".to_vec()
        );
        assert_eq!(
            decompress(&[0, b'x', 1 << 5, 0], 100).unwrap(),
            b"xxxx".to_vec()
        );
        // a long non-overlapping reference
        let mut s = vec![31u8];
        s.extend(0u8..32);
        s.extend([7 << 5, 30 - 2 - 7, 31]); // 30 bytes from 32 back
        let got = decompress(&s, 1000).unwrap();
        assert_eq!(&got[32..], &got[..30]);
    }

    #[test]
    fn corrupt_streams_are_refused() {
        assert!(decompress(&[2 << 5, 9], 100).is_err()); // before the start
        assert!(decompress(&[5, b'a', b'b'], 100).is_err()); // literal past the end
        assert!(decompress(&[0, b'a', 7 << 5], 100).is_err()); // reference cut short
        assert!(decompress(&[0, b'a', 1 << 5], 100).is_err());
        assert!(decompress(&[3, 1, 2, 3, 4], 3).is_err()); // more than announced
        assert!(decompress(&[0, b'a', 7 << 5, 255, 0], 10).is_err());
        assert_eq!(decompress(&[], 0).unwrap(), Vec::<u8>::new());
    }

    #[test]
    fn any_bytes_never_panic() {
        let mut x = 12345u64;
        for _ in 0..2000 {
            let len = (x % 64) as usize;
            let mut s = Vec::with_capacity(len);
            for _ in 0..len {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                s.push((x >> 33) as u8);
            }
            let size = (x % 300) as usize;
            if let Ok(out) = decompress(&s, size) {
                assert!(out.len() <= size);
            }
        }
    }
}
