//! The scheduling environment (issue 20): a batch of independent WNCS, each stepped one slot at a
//! time with its ranking written from outside (an RL agent, or a rule written in Python), the
//! predictors and controllers of the config held fixed. Environment i's episode j is the
//! simulator's run of global index run_offset + i + j E (E environments), so it draws exactly
//! what `simulate` draws for that run: fed the decisions `simulate`'s scheduler made, it gives
//! the same trajectories.
//!
//! Per step: the ranking goes through the uplink's assignment (a pick with no free channel it can
//! use is passed over), then reception and control (slot.rs, stages 4b-6); the reward is minus
//! the slot's stage cost (eq. 7) averaged over the systems; the next slot's stages 1-3 give the
//! next observation, the features of scheduler/learned.rs plus a validity flag per system, padded
//! to `max_systems` rows. An episode ends at the config's horizon (truncated), or when a plant
//! leaves the divergence bound (terminated: that slot's mean cost counts for every slot left, so
//! ending early never pays).

use crate::config::{SchedulerKind, SimConfig};
use crate::draws::InjectedRef;
use crate::error::{Error, Result};
use crate::observation::CLASS_FEATURES;
use crate::prepared::Prepared;
use crate::scheduler::learned::{class_rows, features, ClassRow, FEATURES};
use crate::scheduler::Scheduler;
use crate::slot::RunState;
use rayon::prelude::*;
use std::sync::Arc;

/// Columns of an observation row: the features, then 1 for a system (0 for padding).
pub const OBS_COLS: usize = FEATURES + 1 + CLASS_FEATURES;

/// What one step writes for one environment.
pub struct StepOut<'a> {
    /// The observation after the step (after the automatic reset when the episode ended).
    pub obs: &'a mut [f64],
    /// The last observation of an episode that ended (zeros when it was terminated).
    pub terminal_obs: &'a mut [f64],
    /// Per system (stability, control) cost of the slot, `max_systems` x 2.
    pub costs: &'a mut [f64],
    /// Per channel: the system on it (-1: none), and whether it was received.
    pub scheduled: &'a mut [i64],
    pub success: &'a mut [bool],
    pub reward: &'a mut f64,
    pub terminated: &'a mut bool,
    pub truncated: &'a mut bool,
}

trait OneEnv: Send {
    fn systems(&self) -> usize;
    fn channels(&self) -> usize;
    fn reset(&mut self, obs: &mut [f64]);
    fn step(&mut self, ranked: &[i64], out: StepOut<'_>);
    fn restart(&mut self, first_episode: u64);
    fn started(&self) -> bool;
}

/// A compiled config, its injected draws (tests: the episode of run index r draws run r mod R
/// of them) and its systems' class descriptors (columns FEATURES + 1 .. of their rows).
type Ctx<const D: usize, const N: usize> = (
    Arc<(SimConfig, Prepared<D, N>)>,
    Option<Arc<crate::draws::Injected>>,
    Vec<ClassRow>,
);

struct Env<const D: usize, const N: usize> {
    /// The configs this environment's episodes cycle through (one, unless pooled): episode j of
    /// environment i runs config (i + j E) mod P.
    pool: Arc<Vec<Ctx<D, N>>>,
    /// The current episode's config in `pool`.
    cur: usize,
    run: Option<RunState<'static, D, N, Arc<(SimConfig, Prepared<D, N>)>>>,
    k: usize,
    index: u64,
    n_envs: u64,
    episode: u64,
    feats: Vec<f64>,
}

impl<const D: usize, const N: usize> Env<D, N> {
    fn cfg(&self) -> &SimConfig {
        &self.pool[self.cur].0 .0
    }

    /// Slot k's stages 1-3 and the observation rows (all systems, then zero padding).
    fn observe(&mut self, obs: &mut [f64]) {
        let m = self.cfg().systems.len();
        self.feats.resize(m * FEATURES, 0.0);
        let run = self.run.as_mut().expect("started");
        run.observe(self.k);
        let view = run.view(self.k);
        features(&view, None, &mut self.feats);
        obs.iter_mut().for_each(|v| *v = 0.0);
        for ((row, f), c) in obs
            .chunks_exact_mut(OBS_COLS)
            .zip(self.feats.chunks_exact(FEATURES))
            .zip(&self.pool[self.cur].2)
        {
            row[..FEATURES].copy_from_slice(f);
            row[FEATURES] = 1.0;
            row[FEATURES + 1..].copy_from_slice(c);
        }
    }
}

impl<const D: usize, const N: usize> OneEnv for Env<D, N> {
    fn systems(&self) -> usize {
        self.cfg().systems.len()
    }

    fn channels(&self) -> usize {
        self.cfg().channel.channels
    }

    fn started(&self) -> bool {
        self.run.is_some()
    }

    fn restart(&mut self, first_episode: u64) {
        self.episode = first_episode;
        self.run = None;
    }

    fn reset(&mut self, obs: &mut [f64]) {
        let r = self.index + self.episode * self.n_envs;
        self.episode += 1;
        self.cur = (r % self.pool.len() as u64) as usize;
        let (ctx, injected, _) = &self.pool[self.cur];
        let cfg = &ctx.0;
        let r = match injected {
            Some(_) => r % cfg.run.runs as u64,
            None => r,
        };
        let mut run = RunState::new(
            ctx.clone(),
            injected.clone().map(InjectedRef::Shared),
            r as usize,
            Scheduler::from_config(cfg),
        );
        // The warm-up: fully observed, nobody transmits (a plant cannot leave the bound there
        // unless the config's own controller throws it out; the episode then starts as it is).
        let mut k = 0;
        while k < cfg.run.warmup_slots && k < cfg.run.horizon {
            run.observe(k);
            if run.act(k).is_some() {
                break;
            }
            k += 1;
        }
        self.k = k.min(cfg.run.warmup_slots);
        self.run = Some(run);
        self.observe(obs);
    }

    fn step(&mut self, ranked: &[i64], out: StepOut<'_>) {
        let mm = self.systems();
        let horizon = self.cfg().run.horizon;
        let run = self.run.as_mut().expect("reset before step");
        run.set_ranking(
            ranked
                .iter()
                .filter(|&&a| a >= 0 && (a as usize) < mm)
                .map(|&a| a as usize),
        );
        let diverged = run.act(self.k);
        let mut total = 0.0;
        for (m, &(stab, ctrl)) in run.last_costs().iter().enumerate() {
            out.costs[2 * m] = stab;
            out.costs[2 * m + 1] = ctrl;
            total += stab + ctrl;
        }
        let (on, ok) = run.channel_use();
        out.scheduled.copy_from_slice(on);
        out.success.copy_from_slice(ok);
        let mean = total / mm as f64;
        self.k += 1;
        *out.terminated = diverged.is_some();
        *out.truncated = !*out.terminated && self.k >= horizon;
        *out.reward = if *out.terminated {
            -mean * (horizon + 1 - self.k) as f64
        } else {
            -mean
        };
        if *out.terminated || *out.truncated {
            out.terminal_obs.iter_mut().for_each(|v| *v = 0.0);
            if *out.truncated {
                self.observe(out.terminal_obs);
            }
            self.reset(out.obs);
        } else {
            self.observe(out.obs);
        }
    }
}

/// A batch of scheduling environments, one config each (their M and C may differ; observations
/// are padded to the largest M, actions to the largest C).
pub struct SchedEnvBatch {
    envs: Vec<Box<dyn OneEnv>>,
    max_systems: usize,
    max_channels: usize,
}

fn compile<const D: usize, const N: usize>(mut cfg: SimConfig) -> Result<Ctx<D, N>> {
    let prep = Prepared::<D, N>::new(&cfg, Scheduler::from_config(&cfg).pricing())?;
    let injected = cfg.run.injected.take().map(Arc::new);
    let class = class_rows(&cfg);
    Ok((Arc::new((cfg, prep)), injected, class))
}

/// Environment `index` of `n_envs` on `pool` (one config, or a pool its episodes cycle through).
fn env<const D: usize, const N: usize>(
    pool: Arc<Vec<Ctx<D, N>>>,
    index: u64,
    n_envs: u64,
) -> Box<dyn OneEnv> {
    Box::new(Env::<D, N> {
        pool,
        cur: 0,
        run: None,
        k: 0,
        index,
        n_envs,
        episode: 0,
        feats: Vec::new(),
    })
}

fn compile_all<const D: usize, const N: usize>(
    cfgs: Vec<SimConfig>,
) -> Result<Arc<Vec<Ctx<D, N>>>> {
    Ok(Arc::new(
        cfgs.into_iter()
            .map(compile::<D, N>)
            .collect::<Result<Vec<_>>>()?,
    ))
}

/// Environment `index` of `n_envs` on its own configs; every config has the dimensions (D, N).
fn build<const D: usize, const N: usize>(
    cfgs: Vec<SimConfig>,
    index: u64,
    n_envs: u64,
) -> Result<Box<dyn OneEnv>> {
    Ok(env(compile_all::<D, N>(cfgs)?, index, n_envs))
}

/// `n_envs` environments sharing one compiled pool.
fn build_shared<const D: usize, const N: usize>(
    cfgs: Vec<SimConfig>,
    n_envs: u64,
) -> Result<Vec<Box<dyn OneEnv>>> {
    let pool = compile_all::<D, N>(cfgs)?;
    Ok((0..n_envs)
        .map(|index| env(pool.clone(), index, n_envs))
        .collect())
}

impl SchedEnvBatch {
    /// Environments from their configs (the scheduler of each is replaced by `External`); each
    /// config's seed, run offset and horizon are its environment's, and its injected draws, if
    /// any (tests feed the reference environment the same ones), replace its stream. `max_systems` pads the
    /// observations (at least every config's M).
    pub fn new(cfgs: Vec<SimConfig>, max_systems: usize) -> Result<Self> {
        if cfgs.is_empty() {
            return Err(Error::invalid("n_envs", "at least 1 environment", "0"));
        }
        let n_envs = cfgs.len() as u64;
        let (cfgs, max_channels) = Self::checked(cfgs, max_systems)?;
        let mut envs = Vec::with_capacity(cfgs.len());
        for (i, cfg) in cfgs.into_iter().enumerate() {
            let (d, n) = (cfg.d, cfg.n);
            envs.push(crate::dispatch_dims!(
                (d, n),
                build,
                unreachable!("validated dimensions"),
                vec![cfg],
                i as u64,
                n_envs
            )?);
        }
        Ok(SchedEnvBatch {
            envs,
            max_systems,
            max_channels,
        })
    }

    /// `n_envs` environments whose episodes draw their configs from one pool (a family's fleets):
    /// episode j of environment i runs `cfgs[(i + j n_envs) mod P]` as run i + j n_envs of its
    /// seed, so each (environment, episode) sees a fleet of its own until the pool is used up.
    /// Every config must have the same state and input dimensions.
    pub fn pooled(cfgs: Vec<SimConfig>, n_envs: usize, max_systems: usize) -> Result<Self> {
        if n_envs == 0 {
            return Err(Error::invalid("n_envs", "at least 1 environment", "0"));
        }
        if cfgs.is_empty() {
            return Err(Error::invalid(
                "configs",
                "at least 1 config in the pool",
                "0",
            ));
        }
        let (cfgs, max_channels) = Self::checked(cfgs, max_systems)?;
        let (d, n) = (cfgs[0].d, cfgs[0].n);
        if let Some(i) = cfgs.iter().position(|c| (c.d, c.n) != (d, n)) {
            return Err(Error::invalid(
                "configs",
                format!("every config of the pool with its first's dimensions (D = {d}, N = {n})"),
                format!("config {i} with D = {}, N = {}", cfgs[i].d, cfgs[i].n),
            ));
        }
        let envs = crate::dispatch_dims!(
            (d, n),
            build_shared,
            unreachable!("validated dimensions"),
            cfgs,
            n_envs as u64
        )?;
        Ok(SchedEnvBatch {
            envs,
            max_systems,
            max_channels,
        })
    }

    /// Each config with the external scheduler, validated against `max_systems`; and the largest C.
    fn checked(cfgs: Vec<SimConfig>, max_systems: usize) -> Result<(Vec<SimConfig>, usize)> {
        let mut max_channels = 1;
        let mut out = Vec::with_capacity(cfgs.len());
        for (i, mut cfg) in cfgs.into_iter().enumerate() {
            cfg.scheduler.kind = SchedulerKind::External;
            cfg.run.trajectory_runs.clear();
            cfg.validate()
                .map_err(|e| e.map_param(|p| format!("envs[{i}].{p}")))?;
            if cfg.systems.len() > max_systems {
                return Err(Error::invalid(
                    "max_systems",
                    format!("at least every environment's M ({})", cfg.systems.len()),
                    format!("{max_systems}"),
                ));
            }
            max_channels = max_channels.max(cfg.channel.channels);
            out.push(cfg);
        }
        Ok((out, max_channels))
    }

    pub fn n_envs(&self) -> usize {
        self.envs.len()
    }

    pub fn max_systems(&self) -> usize {
        self.max_systems
    }

    pub fn max_channels(&self) -> usize {
        self.max_channels
    }

    pub fn systems(&self) -> Vec<usize> {
        self.envs.iter().map(|e| e.systems()).collect()
    }

    pub fn channels(&self) -> Vec<usize> {
        self.envs.iter().map(|e| e.channels()).collect()
    }

    /// Starts every environment's episode count at `first_episode` (the next reset begins it).
    pub fn restart(&mut self, first_episode: u64) {
        self.envs.iter_mut().for_each(|e| e.restart(first_episode));
    }

    /// Resets every environment into `obs` (E x max_systems x OBS_COLS).
    pub fn reset(&mut self, obs: &mut [f64]) -> Result<()> {
        let per = self.max_systems * OBS_COLS;
        if obs.len() != self.envs.len() * per {
            return Err(Error::invalid(
                "obs",
                format!("{} values", self.envs.len() * per),
                format!("{}", obs.len()),
            ));
        }
        self.envs
            .par_iter_mut()
            .zip(obs.par_chunks_mut(per))
            .for_each(|(e, o)| e.reset(o));
        Ok(())
    }

    /// One slot of every environment. `actions` is E x L, each row a ranking of any length L
    /// (entries outside 0..M of that environment, and repeats, are skipped; the first that find
    /// a channel transmit, so a ranking longer than C lets later systems stand in for picks that
    /// find none); the outputs are laid out as in `StepOut`, one row per environment.
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        actions: &[i64],
        obs: &mut [f64],
        terminal_obs: &mut [f64],
        costs: &mut [f64],
        scheduled: &mut [i64],
        success: &mut [bool],
        rewards: &mut [f64],
        terminated: &mut [bool],
        truncated: &mut [bool],
    ) -> Result<()> {
        let e = self.envs.len();
        let (mx, cx) = (self.max_systems, self.max_channels);
        let per = mx * OBS_COLS;
        let width = actions.len() / e;
        for (name, got, want) in [
            ("actions", actions.len(), e * width.max(1)),
            ("obs", obs.len(), e * per),
            ("terminal_obs", terminal_obs.len(), e * per),
            ("costs", costs.len(), e * mx * 2),
            ("scheduled", scheduled.len(), e * cx),
            ("success", success.len(), e * cx),
            ("rewards", rewards.len(), e),
            ("terminated", terminated.len(), e),
            ("truncated", truncated.len(), e),
        ] {
            if got != want {
                return Err(Error::invalid(
                    name,
                    format!("{want} values"),
                    format!("{got}"),
                ));
            }
        }
        if self.envs.iter().any(|env| !env.started()) {
            return Err(Error::invalid(
                "step",
                "reset() before the first step",
                "a step",
            ));
        }
        costs.iter_mut().for_each(|c| *c = 0.0);
        scheduled.iter_mut().for_each(|s| *s = -1);
        success.iter_mut().for_each(|s| *s = false);
        self.envs
            .par_iter_mut()
            .zip(actions.par_chunks(width.max(1)))
            .zip(obs.par_chunks_mut(per))
            .zip(terminal_obs.par_chunks_mut(per))
            .zip(costs.par_chunks_mut(mx * 2))
            .zip(scheduled.par_chunks_mut(cx))
            .zip(success.par_chunks_mut(cx))
            .zip(rewards.par_iter_mut())
            .zip(terminated.par_iter_mut())
            .zip(truncated.par_iter_mut())
            .for_each(|(((((((((env, a), o), t), c), s), ok), r), term), trunc)| {
                let ch = env.channels();
                env.step(
                    a,
                    StepOut {
                        obs: o,
                        terminal_obs: t,
                        costs: &mut c[..2 * env.systems()],
                        scheduled: &mut s[..ch],
                        success: &mut ok[..ch],
                        reward: r,
                        terminated: term,
                        truncated: trunc,
                    },
                )
            });
        Ok(())
    }
}
