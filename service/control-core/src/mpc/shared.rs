//! The shared-control cycle of [`MpcController`]: estimate every skill, identify, and bend the
//! identified skill to the constraints; minimal intervention while no skill is identified with
//! the configured confidence (see the parent module for the whole step).

use super::*;
use crate::optimize::HorizonPlan;

/// The chosen skill bent to the constraints this cycle.
struct Bent {
    /// θ̂ carried from the fits' anchor to the plan's start.
    theta_hat: Vec<f64>,
    /// θ* in the operator's frame.
    theta_star: Vec<f64>,
    plan: HorizonPlan,
    timing: Option<PlanTiming>,
}

impl MpcController {
    #[allow(clippy::too_many_arguments)]
    pub(super) fn shared_plan(
        &mut self,
        samples: &[Sample],
        t_c: f64,
        t_s: f64,
        x_s: [f64; 2],
        newest: Sample,
        env: &Environment,
        laps: &mut dyn StageLaps,
    ) -> CoreResult<MpcOutput> {
        let (previous, heading) = self.previous_propagated(t_c, t_s);
        let (fits, t_v) = self.estimate_skills(samples, t_c, heading, laps);
        let slowing = misfit::slowing(samples);
        let (ident, chosen, misfit) = self.identify(&fits, t_v, slowing, laps)?;
        let Some(chosen) = chosen else {
            self.plan_fits.idle();
            let mut out = self.minimal_plan(newest.h, x_s, t_s, env, laps, &ident, &fits)?;
            out.misfit = misfit;
            return Ok(out);
        };
        let identified: &SkillEstimate = fits[chosen].as_ref().map_err(Clone::clone)?;
        let plan_fit = self
            .plan_fits
            .fit(chosen, identified, &self.virtual_window, t_v, heading);
        let fit = plan_fit.as_ref().unwrap_or(identified);
        let bent = self.bend(chosen, fit, previous, (t_c, t_s), x_s, env, laps)?;
        if bent.plan.status == PlanStatus::Infeasible {
            // No admissible bend of the skill this cycle (budget spent, a poor basin): the
            // minimal-intervention plan keeps the constraints where it can. The skill's θ* stays
            // the warm start of the next cycle.
            let mi = minimal_intervention(newest.h, x_s, t_s, env, &self.cfg.optimization)?;
            laps.lap(Stage::Optimize);
            if mi.status != PlanStatus::Infeasible || mi.max_violation < bent.plan.max_violation {
                // The robot follows the MI plan: its phase is no longer the re-timed plan's.
                if let Some(p) = self.shared.as_mut() {
                    p.robot = None;
                }
                let mut out = from_horizon(Mode::MinimalIntervention, &mi);
                recognition_into(&mut out, &ident, &fits);
                out.theta_hat = Some(bent.theta_hat);
                return Ok(out);
            }
        }
        let mut out = from_horizon(Mode::Shared, &bent.plan);
        recognition_into(&mut out, &ident, &fits);
        out.skill = Some(chosen);
        out.switched = ident.switched;
        out.theta_hat = Some(bent.theta_hat);
        out.theta_star = Some(bent.theta_star);
        out.timing = bent.timing;
        Ok(out)
    }

    /// Identification of this cycle's fits (`t_v`: their anchor in the estimation clock;
    /// `slowing`: the stick is being let go): what it found, the skill to bend (`None` when
    /// the cycle plans minimal intervention), and whether the misfit watch fired.
    fn identify(
        &mut self,
        fits: &[CoreResult<SkillEstimate>],
        t_v: f64,
        slowing: bool,
        laps: &mut dyn StageLaps,
    ) -> CoreResult<(Identification, Option<usize>, bool)> {
        let deferred = |f: &CoreResult<SkillEstimate>| matches!(f, Err(CoreError::Deferred { .. }));
        if self.identifier.chosen().is_none() && fits.iter().any(deferred) {
            // Cold starts take their turns, one search per cycle: identification waits until
            // every skill has a fit, so the first to arrive does not win by default.
            self.cold = false;
            let ident = Identification {
                posterior: self.identifier.posterior(),
                log_evidence: vec![None; fits.len()],
                evidence: vec![None; fits.len()],
                chosen: None,
                switched: false,
            };
            return Ok((ident, None, false));
        }
        let dt = (t_v - self.anchor_virtual).max(0.0);
        self.anchor_virtual = t_v;
        let ident = self.identifier.update_results(fits, dt)?;
        laps.lap(Stage::Identify);
        let chosen = match ident.chosen {
            Some(i) if fits[i].is_ok() => i,
            // No evidence yet or the chosen fit failed: keep the operator safe meanwhile.
            _ => {
                // A fit waiting for its search has not failed: starting every skill cold again
                // would defer it once more, for ever.
                self.cold = !fits.iter().any(deferred);
                return Ok((ident, None, false));
            }
        };
        // Every skill's estimator runs every cycle, so the new skill's fit is warm when it is
        // recognised: no cold multi-start after a switch.
        self.cold = false;
        let l = ident.evidence.get(chosen).copied().flatten().map(|e| e[0]);
        let misfit = self
            .misfit
            .update(&self.cfg.misfit, chosen, l, t_v, slowing);
        self.cut.observe(&self.cfg.misfit, misfit, chosen, t_v);
        if misfit || ident.posterior[chosen] < self.cfg.min_confidence {
            // Not sure which skill this is (just after a switch, an ambiguous turn), or the
            // chosen one has stopped fitting: follow the stick within the constraints rather
            // than impose a guess.
            self.shared = None;
            return Ok((ident, None, misfit));
        }
        Ok((ident, Some(chosen), false))
    }

    /// The chosen skill's θ̂, carried from the fits' anchor `t_c` to the plan's start `t_s`, bent
    /// to the constraints (θ*, warm-started from the previous cycle's when the skill is the
    /// same), and remembered as the next cycle's warm start.
    #[allow(clippy::too_many_arguments)]
    fn bend(
        &mut self,
        chosen: usize,
        fit: &SkillEstimate,
        previous: Option<(usize, Vec<f64>)>,
        (t_c, t_s): (f64, f64),
        x_s: [f64; 2],
        env: &Environment,
        laps: &mut dyn StageLaps,
    ) -> CoreResult<Bent> {
        let skill = self.skills[chosen].clone();
        // θ̂ from the anchor t_c to the plan's start t_s: the operator's pattern carried on.
        let theta_hat = if t_s > t_c {
            model::propagate(skill.as_ref(), &fit.theta, t_s - t_c)
        } else {
            fit.theta.clone()
        };
        let warm = previous
            .as_ref()
            .filter(|(skill, _)| *skill == chosen)
            .map(|(_, th)| th.as_slice());
        let retimed = self.retimed(chosen, skill.as_ref(), &theta_hat, t_s);
        let (target, warm, path_speed) = match &retimed {
            None => (&theta_hat, warm, None),
            Some(r) => (&r.theta, r.warm.as_deref(), Some(r.timing.path_speed)),
        };
        let opt = self.optimizer.optimize_retimed(
            skill.as_ref(),
            target,
            x_s,
            t_s,
            env,
            warm,
            path_speed,
        )?;
        laps.lap(Stage::Optimize);
        // θ* in the operator's frame: the heading tie and the status compare it with θ̂.
        let theta_star = match &retimed {
            None => opt.theta.clone(),
            Some(_) if opt.plan.status == PlanStatus::Unconstrained => theta_hat.clone(),
            Some(r) => model::propagate(
                skill.as_ref(),
                &opt.theta,
                -r.timing.lead / opt.theta[model::V0],
            ),
        };
        let timing = retimed.as_ref().map(|r| r.timing);
        self.shared = Some(PreviousShared {
            skill: chosen,
            t_c: t_s,
            theta_star: theta_star.clone(),
            robot: retimed.map(|r| profile::RobotPhase {
                theta_star: opt.theta,
                timing: r.timing,
            }),
        });
        Ok(Bent {
            theta_hat,
            theta_star,
            plan: opt.plan,
            timing,
        })
    }

    /// The previous θ*, propagated to this plan's start t_s (the warm start, with its skill)
    /// and, when the heading is tied, its heading at the fits' anchor t_c (the heading tie,
    /// paper, method §2).
    fn previous_propagated(&self, t_c: f64, t_s: f64) -> (Option<(usize, Vec<f64>)>, Option<f64>) {
        let previous = self.shared.as_ref().map(|p| {
            let skill = self.skills[p.skill].as_ref();
            (p.skill, model::propagate(skill, &p.theta_star, t_s - p.t_c))
        });
        let heading = self
            .shared
            .as_ref()
            .filter(|_| self.cfg.tie_heading)
            .map(|p| {
                let skill = self.skills[p.skill].as_ref();
                model::propagate(skill, &p.theta_star, t_c - p.t_c)[ALPHA]
            });
        (previous, heading)
    }

    /// Every skill's fit at `t_c` and `t_c` in the estimation clock.
    fn estimate_skills(
        &mut self,
        samples: &[Sample],
        t_c: f64,
        heading: Option<f64>,
        laps: &mut dyn StageLaps,
    ) -> (Vec<CoreResult<SkillEstimate>>, f64) {
        // Estimation runs on the clock without the pauses (`pause`); the plan on real time.
        let mut window = std::mem::take(&mut self.virtual_window);
        self.pauses.map(samples, &mut window);
        let t_v = self.pauses.virtual_time(t_c).unwrap_or(t_c);
        // Until the longest window that reads these samples (the plans' own, if any) has passed.
        let window_s = self.cfg.longest_window_s();
        self.cut.apply(&self.cfg.misfit, &mut window, t_v, window_s);
        let fits = estimate_all(
            &mut self.estimators,
            &mut self.searches,
            &window,
            t_v,
            heading,
            self.cold,
        );
        self.virtual_window = window;
        laps.lap(Stage::Estimate);
        (fits, t_v)
    }

    /// The minimal-intervention plan of a shared-control cycle, with what identification found.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn minimal_plan(
        &mut self,
        h: [f64; 2],
        x_s: [f64; 2],
        t_s: f64,
        env: &Environment,
        laps: &mut dyn StageLaps,
        ident: &Identification,
        fits: &[CoreResult<SkillEstimate>],
    ) -> CoreResult<MpcOutput> {
        let plan = minimal_intervention(h, x_s, t_s, env, &self.cfg.optimization)?;
        laps.lap(Stage::Optimize);
        let mut out = from_horizon(Mode::MinimalIntervention, &plan);
        recognition_into(&mut out, ident, fits);
        Ok(out)
    }
}

/// What identification found, into a shared-control cycle's output.
fn recognition_into(
    out: &mut MpcOutput,
    ident: &Identification,
    fits: &[CoreResult<SkillEstimate>],
) {
    out.identified = ident.chosen;
    out.confidence = ident
        .chosen
        .and_then(|c| ident.posterior.get(c))
        .copied()
        .unwrap_or(0.0);
    out.posterior = ident.posterior.clone();
    out.evidence = ident.evidence.clone();
    out.fits = summarise(fits);
}

fn summarise(fits: &[CoreResult<SkillEstimate>]) -> Vec<Option<SkillFit>> {
    fits.iter()
        .map(|f| {
            f.as_ref().ok().map(|f| SkillFit {
                theta: f.theta.clone(),
                data_cost: f.data_cost,
                iterations: f.iterations,
            })
        })
        .collect()
}
