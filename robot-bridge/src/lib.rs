//! Robot bridge: joint plans to KUKA LWR commands over FRI 1.x.

pub mod fri;
