//! The one error type of the core: bad input, naming the argument at fault.

use std::fmt;

/// Input the core refuses, with the name of the argument and what was expected.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InputError {
    /// Name of the offending argument, as the user-facing API spells it.
    pub arg: &'static str,
    /// What was wrong and what was expected.
    pub msg: String,
}

impl InputError {
    pub fn new(arg: &'static str, msg: impl Into<String>) -> Self {
        Self {
            arg,
            msg: msg.into(),
        }
    }
}

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.arg, self.msg)
    }
}

impl std::error::Error for InputError {}

/// Result alias of the core.
pub type Result<T> = std::result::Result<T, InputError>;
