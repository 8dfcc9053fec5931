//! A run's random draws: its own seeded stream, or arrays injected by a test so that the Rust core
//! and the numpy reference simulator consume identical numbers.

use crate::rng::Rng;

/// Pre-drawn standard normals and uniforms, for testing against the reference simulator.
/// Layouts (row-major): plant (R, K, M, D), channel (R, K, M, C x normals per H: the C
/// sub-channels' draws one after another), receiver (R, K, M, rows of F), uniform (R, K, C), policy (R, K, M, N) normals of stochastic policies, restarts
/// (R, K, M, D x gpr_restarts x 2) uniforms of the GPR refit's starting points. Runs are indexed
/// from 0 within the call.
#[derive(Debug, Clone)]
pub struct Injected {
    pub plant: Vec<f64>,
    pub channel: Vec<f64>,
    pub receiver: Vec<f64>,
    pub uniform: Vec<f64>,
    pub policy: Vec<f64>,
    pub restarts: Vec<f64>,
}

/// Which injected array a draw comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    Plant,
    Channel,
    Receiver,
    Policy,
    Restarts,
}

/// Injected draws borrowed for one call (`simulate`) or shared by an environment that outlives
/// its config's borrow (the scheduling environment).
#[derive(Clone)]
pub enum InjectedRef<'a> {
    Borrowed(&'a Injected),
    Shared(std::sync::Arc<Injected>),
}

impl InjectedRef<'_> {
    fn get(&self) -> &Injected {
        match self {
            InjectedRef::Borrowed(i) => i,
            InjectedRef::Shared(i) => i,
        }
    }
}

/// Source of a run's random draws: the run's own stream, or injected arrays.
pub struct Draws<'a> {
    rng: Rng,
    inj: Option<(InjectedRef<'a>, usize)>,
    systems: usize,
    horizon: usize,
    channels: usize,
}

impl<'a> Draws<'a> {
    pub fn new(
        rng: Rng,
        inj: Option<(InjectedRef<'a>, usize)>,
        systems: usize,
        horizon: usize,
        channels: usize,
    ) -> Self {
        Draws {
            rng,
            inj,
            systems,
            horizon,
            channels,
        }
    }

    fn injected(&self, src: Source) -> Option<(&[f64], usize)> {
        self.inj.as_ref().map(|(inj, r)| {
            let inj = inj.get();
            let a: &[f64] = match src {
                Source::Plant => &inj.plant,
                Source::Channel => &inj.channel,
                Source::Receiver => &inj.receiver,
                Source::Policy => &inj.policy,
                Source::Restarts => &inj.restarts,
            };
            (a, *r)
        })
    }

    /// Slot k's `out.len()` standard normals of system m (for `Restarts`: uniforms in [0, 1)):
    /// the run's stream, or the injected array laid out as (run, slot, system, draw). A slot past
    /// the injected horizon (only the scheduling environment's look at the slot after its last,
    /// for the terminal observation) draws from the stream.
    pub fn fill(&mut self, src: Source, k: usize, m: usize, out: &mut [f64]) {
        match self.injected(src).filter(|_| k < self.horizon) {
            Some((a, r)) => {
                let per = out.len();
                let off = ((r * self.horizon + k) * self.systems + m) * per;
                out.copy_from_slice(&a[off..off + per]);
            }
            None if src == Source::Restarts => out.iter_mut().for_each(|v| *v = self.rng.uniform()),
            None => self.rng.fill_normal(out),
        }
    }

    /// The slot's i-th uniform, i < C (the random scheduler).
    pub fn uniform(&mut self, k: usize, i: usize) -> f64 {
        match &self.inj {
            Some((inj, r)) if k < self.horizon => {
                inj.get().uniform[(r * self.horizon + k) * self.channels + i]
            }
            _ => self.rng.uniform(),
        }
    }
}
