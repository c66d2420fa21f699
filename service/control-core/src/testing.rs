//! Helpers shared by the crate's unit tests (compiled only for them).
//!
//! Contract: test code only; nothing here is part of the crate's API.

/// `T::default()` with one change, e.g. a configuration with a single bad setting.
pub(crate) fn with<T: Default>(change: impl FnOnce(&mut T)) -> T {
    let mut t = T::default();
    change(&mut t);
    t
}
