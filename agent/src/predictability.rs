//! Predictability, thesis eqs 180–181.
//!
//! Node i keeps `p_ip ∈ [−1, 1]` for every agent p: how well its local model
//! of p (the peer estimate of eqs 183–184) predicts what p then reports.
//! Everyone starts at 0.
//!
//! * eq 180, no data from p this tick: `p_ip ← sat[p_ip − λ3]`, a linear
//!   decay towards −1: a node not heard from becomes less predictable.
//! * eq 181, data from p arrived: `p_ip ← sat[p_ip + λ4 − λ5·‖x̂_p − x_ip‖]`,
//!   where the error is the distance (m) between i's prediction of p's
//!   position and the position p reported. Small errors raise it.
//!
//! Both are per tick. A step that covers several ticks (a realtime agent
//! that fell behind) applies eq 180 for every tick without data, and
//! eq 181 once for the tick of the data.
//!
//! Predictability feeds the trust update (DESIGN.md's λ6 term, see
//! [`crate::trust`]) and the IN utility's γ term (eq 193, see
//! [`crate::links`]). Only the position enters the error, as in the thesis's
//! `‖x̂_p − x_ip‖` read over the positional part of the state: heading and
//! speed have other units and would need weights the thesis does not give.

use swarm_common::scenario::Params;

/// p_ip ← sat[p_ip − λ3] if no data from p this tick (`errors[p] == None`);
/// p_ip ← sat[p_ip + λ4 − λ5·err] with err = ‖x̂_p − x_ip‖ (position error in
/// metres between i's prediction and the received state) when data arrived.
/// Entry `self_index` is unchanged. A non-finite error (a broken estimate)
/// counts as an infinitely bad prediction: the entry drops to −1.
///
/// `ticks` is how many ticks the step covers (1 normally): the ticks
/// without data each apply the decay, so an entry with data gets
/// `ticks − 1` decays and then the rise, one without `ticks` decays.
pub fn update_predictability(
    params: &Params,
    self_index: usize,
    predictability: &mut [f64],
    errors: &[Option<f64>],
    ticks: u64,
) {
    debug_assert_eq!(errors.len(), predictability.len(), "one error per agent");
    for (p, (value, error)) in predictability.iter_mut().zip(errors).enumerate() {
        if p == self_index {
            continue;
        }
        // Decays of equal sign: clamping once equals clamping every tick.
        let quiet = |ticks: u64| (*value - params.lambda3 * ticks as f64).clamp(-1.0, 1.0);
        let next = match *error {
            None => quiet(ticks),
            Some(err) if err.is_finite() => {
                quiet(ticks.saturating_sub(1)) + params.lambda4 - params.lambda5 * err.abs()
            }
            Some(_) => -1.0,
        };
        *value = next.clamp(-1.0, 1.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// λ3 = 0.01, λ4 = 0.05, λ5 = 2.
    fn params() -> Params {
        Params {
            lambda3: 0.01,
            lambda4: 0.05,
            lambda5: 2.0,
            ..Params::default()
        }
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn decays_by_lambda3_without_data() {
        let mut p = [0.0, 0.0, 0.4];
        update_predictability(&params(), 0, &mut p, &[None, None, None], 1);
        assert_eq!(p[0], 0.0, "self is unchanged");
        assert!(close(p[1], -0.01) && close(p[2], 0.39), "{p:?}");
    }

    #[test]
    fn rises_by_lambda4_minus_lambda5_err_with_data() {
        // err = 0.01 m: 0 + 0.05 − 2·0.01 = 0.03; err = 0.1 m: 0.2 + 0.05 − 0.2 = 0.05.
        let mut p = [0.0, 0.0, 0.2];
        update_predictability(&params(), 0, &mut p, &[None, Some(0.01), Some(0.1)], 1);
        assert!(close(p[1], 0.03) && close(p[2], 0.05), "{p:?}");
        // A large error lowers it: 0.03 + 0.05 − 2·0.5 = −0.92.
        update_predictability(&params(), 0, &mut p, &[None, Some(0.5), None], 1);
        assert!(close(p[1], -0.92), "{p:?}");
    }

    #[test]
    fn saturates_at_plus_and_minus_one() {
        let mut p = [0.0, -0.995, 0.99, 0.0, 0.0];
        let errors = [None, None, Some(0.0), Some(10.0), Some(f64::NAN)];
        update_predictability(&params(), 0, &mut p, &errors, 1);
        assert_eq!(p, [0.0, -1.0, 1.0, -1.0, -1.0]);
        // Held at the bounds.
        update_predictability(
            &params(),
            0,
            &mut p,
            &[None, None, Some(0.0), None, None],
            1,
        );
        assert_eq!(p, [0.0, -1.0, 1.0, -1.0, -1.0]);
    }

    #[test]
    fn a_step_over_several_ticks_equals_the_ticks_one_by_one() {
        let errors = [None, None, Some(0.02), Some(0.3)];
        for start in [[0.0, 0.5, -0.2, 0.9], [0.0, -0.995, -0.99, 0.02]] {
            let mut at_once = start;
            update_predictability(&params(), 0, &mut at_once, &errors, 4);
            let mut by_tick = start;
            for _ in 0..3 {
                update_predictability(&params(), 0, &mut by_tick, &[None; 4], 1);
            }
            update_predictability(&params(), 0, &mut by_tick, &errors, 1);
            for (a, b) in at_once.iter().zip(&by_tick) {
                assert!(close(*a, *b), "{at_once:?} vs {by_tick:?}");
            }
        }
        // Four quiet ticks from 0.5: 0.5 − 4·0.01.
        let mut p = [0.0, 0.5];
        update_predictability(&params(), 0, &mut p, &[None, None], 4);
        assert!(close(p[1], 0.46), "{p:?}");
    }
}
