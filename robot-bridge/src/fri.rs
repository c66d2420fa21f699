//! FRI 1.x codec (to be written).
