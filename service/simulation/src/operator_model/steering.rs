//! The steering rule of an operator who keeps to the board.
//!
//! The operator watches the commanded point (its direct-control position `x_DC`, seen `lag`
//! late) and judges where its path centre is, `c = x_DC − σ e(ψ)` (the pattern's current
//! offset removed, so the weave itself does not make them steer). With the region shrunk by
//! the pattern amplitude `a` (so that `c` inside it keeps the whole pattern on the board),
//!
//! ```text
//! d(p)   = signed distance of p inside [min + a, max − a]     (negative outside)
//! d_eff  = min(d(c), d(c + L e(α)))                           look ahead L along the heading
//! w      = clamp(1 − d_eff / band, 0, 1)                      0 well inside, 1 at the edge
//! Δ      = wrap(angle(centre − c) − α)                        turn needed to face the centre
//! turn   = Δ / (π/2)        if |Δ| <= π/2                     centre ahead: turn towards it
//!          ±1               otherwise                         a reversal, at full curvature
//! φ0 ← (1 − w) κ_script + w κ_max turn,   φ1 ← (1 − w) φ1_script
//! ```
//!
//! A reversal picks its side once, when it begins: the side whose full-curvature circle
//! (centre `c ± N(α)/κ_max`) lies deeper inside the box, which is where a U-turn fits; it
//! then keeps that side until the centre is ahead again, so noise in `c` cannot flip the turn
//! back and forth and cancel it. Far from the edge the path is the script's; near it the
//! operator turns back towards the board centre. This models an operator who keeps to the
//! board, not an optimal one.

use std::f64::consts::FRAC_PI_2;

use super::SteeringRegion;
use control_core::skill::wrap_angle;

/// Signed distance of `p` inside the box `[lo, hi]` (negative outside, along the worst axis).
fn inside_distance(p: [f64; 2], lo: [f64; 2], hi: [f64; 2]) -> f64 {
    (p[0] - lo[0])
        .min(hi[0] - p[0])
        .min(p[1] - lo[1])
        .min(hi[1] - p[1])
}

/// What the steering decided at one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Steer {
    /// Curvature to set at the tick (1/m).
    pub phi0: f64,
    /// Curvature rate to keep until the next tick (1/m²).
    pub phi1: f64,
    /// Turn direction used (+1 left, −1 right), remembered for the hysteresis.
    pub turn_sign: f64,
}

/// Applies the rule. `centre_estimate` is `c`, `heading` the underlying `α`, `amplitude` the
/// pattern's `a`, `(kappa_script, phi1_script)` the script's curvature and its rate now.
pub(super) fn steer(
    region: &SteeringRegion,
    centre_estimate: [f64; 2],
    heading: f64,
    amplitude: f64,
    (kappa_script, phi1_script): (f64, f64),
    previous_turn_sign: f64,
) -> Steer {
    let mut lo = [0.0; 2];
    let mut hi = [0.0; 2];
    let mut centre = [0.0; 2];
    for d in 0..2 {
        centre[d] = 0.5 * (region.min[d] + region.max[d]);
        // A pattern wider than the region collapses the box to its centre line.
        lo[d] = (region.min[d] + amplitude).min(centre[d]);
        hi[d] = (region.max[d] - amplitude).max(centre[d]);
    }
    let (sin_a, cos_a) = heading.sin_cos();
    let ahead = [
        centre_estimate[0] + region.look_ahead_m * cos_a,
        centre_estimate[1] + region.look_ahead_m * sin_a,
    ];
    let d_eff = inside_distance(centre_estimate, lo, hi).min(inside_distance(ahead, lo, hi));
    let w = (1.0 - d_eff / region.band_m).clamp(0.0, 1.0);

    let to_centre = (centre[1] - centre_estimate[1]).atan2(centre[0] - centre_estimate[0]);
    let delta = wrap_angle(to_centre - heading);
    let (turn, turn_sign) = if w == 0.0 {
        // Free of the edge: no turn, and the next reversal chooses its side afresh.
        (0.0, 0.0)
    } else if delta.abs() <= FRAC_PI_2 {
        // The centre is ahead: turn towards it, in proportion.
        let turn = delta / FRAC_PI_2;
        (
            turn,
            if turn == 0.0 {
                previous_turn_sign
            } else {
                turn.signum()
            },
        )
    } else if previous_turn_sign != 0.0 {
        // A reversal under way keeps its side.
        (previous_turn_sign, previous_turn_sign)
    } else {
        // A new reversal: the side whose full-curvature circle has more room.
        let radius = 1.0 / region.max_curvature;
        let room = |side: f64| {
            let m = [
                centre_estimate[0] - side * radius * sin_a,
                centre_estimate[1] + side * radius * cos_a,
            ];
            inside_distance(m, lo, hi)
        };
        let side = if room(1.0) >= room(-1.0) { 1.0 } else { -1.0 };
        (side, side)
    };
    let kappa_turn = region.max_curvature * turn;
    Steer {
        phi0: (1.0 - w) * kappa_script + w * kappa_turn,
        phi1: (1.0 - w) * phi1_script,
        turn_sign,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn no_steering_well_inside_and_full_turn_at_the_edge() {
        let region = SteeringRegion {
            look_ahead_m: 0.05,
            ..SteeringRegion::standard_board()
        };
        // At the centre heading +x: 0.2 m from every edge (and 0.25 m ahead), more than the
        // band, so the script's curvature stands.
        let s = steer(&region, [0.0, 0.0], 0.0, 0.0, (1.5, 0.5), 0.0);
        assert_eq!((s.phi0, s.phi1), (1.5, 0.5));
        // At the right edge heading +x (outwards): the centre is behind, turn at κ_max.
        let s = steer(&region, [0.3, 0.05], 0.0, 0.05, (1.5, 0.5), 0.0);
        assert_eq!(s.phi1, 0.0);
        assert!((s.phi0.abs() - region.max_curvature).abs() < 1e-12);
        // Heading back inwards at the edge: almost no turn needed.
        let s = steer(&region, [0.3, 0.0], PI, 0.05, (0.0, 0.0), 0.0);
        assert!(s.phi0.abs() < 1e-9);
    }

    #[test]
    fn a_reversal_turns_towards_the_room_and_keeps_its_side() {
        let region = SteeringRegion::standard_board();
        // Heading +x at the right edge, above the centre line: the room is below, turn right.
        let s = steer(&region, [0.2, 0.05], 0.0, 0.05, (0.0, 0.0), 0.0);
        assert!(s.phi0 < 0.0 && s.turn_sign == -1.0);
        // Below the centre line: turn left.
        let s = steer(&region, [0.2, -0.05], 0.0, 0.05, (0.0, 0.0), 0.0);
        assert!(s.phi0 > 0.0 && s.turn_sign == 1.0);
        // A reversal under way keeps its side even where the other side has more room.
        let s = steer(&region, [0.2, -0.05], 0.0, 0.05, (0.0, 0.0), -1.0);
        assert!(s.phi0 < 0.0 && s.turn_sign == -1.0);
        // Free of the edge (a large region), the memory is cleared.
        let large = SteeringRegion::new([-1.0, -1.0], [1.0, 1.0]);
        let s = steer(&large, [0.0, 0.0], 0.0, 0.0, (0.0, 0.0), -1.0);
        assert_eq!((s.phi0, s.turn_sign), (0.0, 0.0));
    }
}
