//! Bindings of the file readers' kernels: the LZF decoder (`lzf_decompress`, for
//! `binary_compressed` PCD files) and the parser of lines of numbers (`parse_number_lines`,
//! for text clouds and ASCII PCD / PLY / OFF bodies).

use super::detached;
use crate::{lzf, text};
use numpy::{IntoPyArray, PyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// Decodes an LZF stream into at most `size` bytes (a uint8 array); a corrupt stream, or one
/// that decodes to more than `size` bytes, raises ValueError. The GIL is released.
#[pyfunction]
fn lzf_decompress<'py>(
    py: Python<'py>,
    data: &[u8],
    size: usize,
) -> PyResult<Bound<'py, PyArray1<u8>>> {
    let out =
        detached(py, || lzf::decompress(data, size))?.map_err(|e| PyValueError::new_err(e.msg))?;
    Ok(out.into_pyarray(py))
}

type NumberLines<'py> = (
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray1<i64>>,
    i64,
);

/// `(values, counts, lines, bad)`: every number of `data`, the count of numbers on each
/// non-blank line and that line's index (from 0); `bad` is -1, or the index of the first
/// line with a word that is not a number (the arrays are then empty). The GIL is released.
#[pyfunction]
fn parse_number_lines<'py>(
    py: Python<'py>,
    data: &[u8],
    comments: bool,
    commas: bool,
) -> PyResult<NumberLines<'py>> {
    let (parsed, bad) = match detached(py, || text::parse_lines(data, comments, commas))? {
        Ok(lines) => (lines, -1),
        Err(line) => (text::Lines::default(), line as i64),
    };
    Ok((
        parsed.values.into_pyarray(py),
        parsed.counts.into_pyarray(py),
        parsed.lines.into_pyarray(py),
        bad,
    ))
}

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(lzf_decompress, m)?)?;
    m.add_function(wrap_pyfunction!(parse_number_lines, m)?)?;
    Ok(())
}
