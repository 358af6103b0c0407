//! Lines of numbers, parsed in one pass: the text point clouds (`.xyz`, `.txt`, `.csv`) and
//! the ASCII bodies of PCD, PLY and OFF files.
//!
//! Lines are split on `\n`, numbers on ASCII whitespace (and `,` when asked); `#` starts a
//! comment that runs to the end of its line (when asked). A number is what Rust's `f64`
//! parser reads: `1`, `-2.5`, `.5`, `1.`, `3e-4`, `inf`, `nan` (any case); anything else —
//! `0x10`, `1_000`, `1.5.3`, `1-2`, a NUL — makes the whole block refused, naming the line.

/// The numbers of the non-blank lines of a block.
#[derive(Debug, Default, PartialEq)]
pub struct Lines {
    /// Every number, in order.
    pub values: Vec<f64>,
    /// How many numbers each non-blank line holds.
    pub counts: Vec<i64>,
    /// The index (from 0) of each non-blank line among all the block's lines.
    pub lines: Vec<i64>,
}

const POW10: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
];

/// A plain decimal (`-12.345`, `6e-3`) of at most 19 digits starting at `src[i]`, read
/// exactly (Clinger's fast path: a mantissa below 2^53 times or over an exact power of ten,
/// rounded once), and where it ends; None for anything else, which `str::parse` then reads
/// or refuses. The caller checks that the word ends there.
#[inline]
fn fast_prefix(w: &[u8], mut i: usize) -> Option<(f64, usize)> {
    let neg = match w.get(i)? {
        b'-' => {
            i += 1;
            true
        }
        b'+' => {
            i += 1;
            false
        }
        _ => false,
    };
    let (mut mant, mut digits, mut exp) = (0u64, 0u32, 0i32);
    while i < w.len() && w[i].is_ascii_digit() {
        mant = mant.wrapping_mul(10).wrapping_add((w[i] - b'0') as u64);
        digits += 1;
        i += 1;
    }
    if i < w.len() && w[i] == b'.' {
        i += 1;
        while i < w.len() && w[i].is_ascii_digit() {
            mant = mant.wrapping_mul(10).wrapping_add((w[i] - b'0') as u64);
            digits += 1;
            exp -= 1;
            i += 1;
        }
    }
    if digits == 0 || digits > 19 {
        return None;
    }
    if i < w.len() && (w[i] == b'e' || w[i] == b'E') {
        i += 1;
        let sign = match w.get(i) {
            Some(b'-') => {
                i += 1;
                -1
            }
            Some(b'+') => {
                i += 1;
                1
            }
            _ => 1,
        };
        let (mut e, start) = (0i32, i);
        while i < w.len() && w[i].is_ascii_digit() && i - start < 4 {
            e = e * 10 + (w[i] - b'0') as i32;
            i += 1;
        }
        if i == start {
            return None;
        }
        exp += sign * e;
    }
    if mant > 1 << 53 || !(-22..=22).contains(&exp) {
        return None;
    }
    let v = mant as f64;
    let v = if exp < 0 {
        v / POW10[(-exp) as usize]
    } else {
        v * POW10[exp as usize]
    };
    Some((if neg { -v } else { v }, i))
}

/// A whole word as a number (the fast path, else `str::parse`): the tests' reference.
#[cfg(test)]
#[inline]
fn number(word: &[u8]) -> Option<f64> {
    match fast_prefix(word, 0) {
        Some((v, end)) if end == word.len() => Some(v),
        _ => std::str::from_utf8(word).ok()?.parse::<f64>().ok(),
    }
}

/// The numbers of `src`, or the index (from 0) of the first line holding a word that is not
/// a number. A big block is cut at line ends and its parts read in parallel (on the
/// kernels' pool).
pub fn parse_lines(src: &[u8], comments: bool, commas: bool) -> Result<Lines, usize> {
    const PART: usize = 1 << 19;
    let parts = (src.len() / PART).clamp(1, rayon::current_num_threads().max(1) * 2);
    if parts == 1 {
        return parse_part(src, comments, commas);
    }
    // cut points just after a '\n', and the number of lines before each part
    let mut cuts = vec![0usize];
    for k in 1..parts {
        let at = (src.len() * k / parts).max(*cuts.last().unwrap_or(&0));
        match src[at..].iter().position(|&b| b == b'\n') {
            Some(p) => cuts.push(at + p + 1),
            None => break,
        }
    }
    cuts.push(src.len());
    cuts.dedup();
    let pieces: Vec<&[u8]> = cuts.windows(2).map(|w| &src[w[0]..w[1]]).collect();
    let results: Vec<(Result<Lines, usize>, usize)> = {
        use rayon::prelude::*;
        pieces
            .par_iter()
            .map(|p| {
                (
                    parse_part(p, comments, commas),
                    p.iter().filter(|&&b| b == b'\n').count(),
                )
            })
            .collect()
    };
    let mut out = Lines::default();
    let mut before = 0usize;
    for (result, newlines) in results {
        let part = result.map_err(|line| before + line)?;
        out.values.extend_from_slice(&part.values);
        out.counts.extend_from_slice(&part.counts);
        out.lines
            .extend(part.lines.iter().map(|&l| l + before as i64));
        before += newlines;
    }
    Ok(out)
}

fn parse_part(src: &[u8], comments: bool, commas: bool) -> Result<Lines, usize> {
    // what ends a word: whitespace, a comma (if commas), '#' (if comments)
    let mut ends = [false; 256];
    for b in [b' ', b'\t', b'\r', b'\n', 0x0b, 0x0c] {
        ends[b as usize] = true;
    }
    ends[b',' as usize] = commas;
    ends[b'#' as usize] = comments;
    let mut out = Lines {
        values: Vec::with_capacity(src.len() / 8),
        ..Lines::default()
    };
    let (n, mut i, mut line, mut count) = (src.len(), 0usize, 0usize, 0i64);
    while i < n {
        let b = src[i];
        if b == b'\n' {
            if count > 0 {
                out.counts.push(count);
                out.lines.push(line as i64);
                count = 0;
            }
            line += 1;
            i += 1;
        } else if comments && b == b'#' {
            i += src[i..].iter().position(|&c| c == b'\n').unwrap_or(n - i);
        } else if ends[b as usize] {
            i += 1;
        } else {
            // read the number where it starts; a word the fast path does not end is
            // scanned to its end and read (or refused) by the standard parser
            let v = match fast_prefix(src, i) {
                Some((v, end)) if end == n || ends[src[end] as usize] => {
                    i = end;
                    v
                }
                _ => {
                    let start = i;
                    while i < n && !ends[src[i] as usize] {
                        i += 1;
                    }
                    let word = std::str::from_utf8(&src[start..i]).ok();
                    word.and_then(|w| w.parse::<f64>().ok()).ok_or(line)?
                }
            };
            out.values.push(v);
            count += 1;
        }
    }
    if count > 0 {
        out.counts.push(count);
        out.lines.push(line as i64);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_comments_and_commas() {
        let got = parse_lines(b"1 2 3\n\n4,5\t6 # x y\r\n  .5 1. -inf\n", true, true).unwrap();
        assert_eq!(got.counts, vec![3, 3, 3]);
        assert_eq!(got.lines, vec![0, 2, 3]);
        assert_eq!(&got.values[..6], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(got.values[6..8], [0.5, 1.0]);
        assert!(got.values[8].is_infinite() && got.values[8] < 0.0);
        assert!(parse_lines(b"NaN Infinity 1e-3", false, false)
            .unwrap()
            .values[0]
            .is_nan());
        assert_eq!(parse_lines(b"", false, false).unwrap(), Lines::default());
        assert_eq!(
            parse_lines(b" \n \n", false, false).unwrap(),
            Lines::default()
        );
    }

    #[test]
    fn the_fast_path_reads_as_the_standard_parser() {
        let mut x = 99u64;
        let mut next = || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            x >> 11
        };
        for _ in 0..200_000 {
            let v = f64::from_bits((next() << 11) | (next() % 2048));
            let digits = (next() % 20) as usize;
            let forms = [
                format!("{v:.digits$}"),
                format!("{v:.digits$e}"),
                format!("{}", (next() % 100_000) as f64 / 1000.0),
                format!(
                    "-{}.{:0w$}",
                    next() % 1000,
                    next() % 1_000_000,
                    w = digits % 7
                ),
                format!("{}e{}", next() % 10_000_000, (next() % 50) as i64 - 25),
                format!("{}", v),
            ];
            for f in forms {
                let want = f.parse::<f64>().ok();
                let got = number(f.as_bytes());
                assert_eq!(got.map(f64::to_bits), want.map(f64::to_bits), "{f}");
            }
        }
        for w in [
            "1.",
            ".5",
            "+.5",
            "-0",
            "0e0",
            "1e22",
            "9007199254740993",
            "1e-22",
            "123e+4",
        ] {
            assert_eq!(number(w.as_bytes()), w.parse::<f64>().ok(), "{w}");
        }
        for w in [".", "e5", "1e", "1e+", "--1", "1..2", "+", ""] {
            assert_eq!(number(w.as_bytes()), None, "{w}");
        }
    }

    #[test]
    fn big_blocks_read_in_parts_as_in_one() {
        let mut text = Vec::new();
        for i in 0..200_000 {
            text.extend(format!("{i} {}.5 -{i}e-3\n\n", i % 7).bytes());
        }
        let whole = parse_part(&text, false, false).unwrap();
        assert_eq!(parse_lines(&text, false, false).unwrap(), whole);
        assert_eq!(whole.counts.len(), 200_000);
        assert_eq!(whole.lines[199_999], 399_998);
        let n = text.len();
        text[n - 5] = b'x';
        assert_eq!(parse_lines(&text, false, false), Err(399_998));
    }

    #[test]
    fn words_that_are_not_numbers() {
        for bad in [
            &b"1 2\n3 x"[..],
            b"1 2\n0x10",
            b"1 2\n1_000",
            b"1 2\n1.5.3",
            b"1 2\n1-2",
            b"1 2\n1\x00",
            b"1 2\n\xc3\xa9",
            b"1 2\n1,2",
            b"1 2\n# c",
        ] {
            assert_eq!(parse_lines(bad, false, false), Err(1), "{bad:?}");
        }
        assert!(parse_lines(b"1 2\n# c", true, false).is_ok());
        assert!(parse_lines(b"1 2\n1,2", false, true).is_ok());
    }
}
