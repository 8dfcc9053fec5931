//! What a run returns: its time-averaged costs per system, its counters, the prediction error
//! by age, and the recorded trajectory.

/// Per-slot trajectories of one run, row-major over (K, M, .).
#[derive(Debug, Clone, Default)]
pub struct Trajectory {
    pub x: Vec<f64>,
    pub u: Vec<f64>,
    pub x_used: Vec<f64>,
    pub aoi: Vec<f64>,
    pub power: Vec<f64>,
    pub scheduled: Vec<i64>,
    pub success: Vec<bool>,
}

/// Time-averaged outcome of one run, per system (NaN when the run diverged).
#[derive(Debug, Clone)]
pub struct RunOutput {
    pub stability: Vec<f64>,
    pub control: Vec<f64>,
    pub aoi: Vec<f64>,
    pub power: Vec<f64>,
    pub comm: Vec<f64>,
    /// Slot and system at which the run was stopped, or -1.
    pub diverged_slot: i64,
    pub diverged_system: i64,
    /// Slots where A - B Phi was not Schur stable and Z = I was used (summed over systems).
    pub z_fallbacks: u64,
    /// Slots where the online gain fit was singular and the offline fit was used.
    pub gain_fallbacks: u64,
    pub transmissions: u64,
    pub successes: u64,
    /// Slots in which the scheduler chose differently from max-age (every scheduler).
    pub ca_differs: u64,
    /// Prediction error by age: sum of ||x_hat - x||^2 and count over (slot, system) with AoI
    /// beta(k-1) = a, for a = 1..AGE_BINS (the last bin holds every older age).
    pub pred_err_sq: Vec<f64>,
    pub pred_err_n: Vec<u64>,
    /// The same per shadow predictor, shadow-major (`shadow_predictors.len()` x AGE_BINS).
    pub shadow_err_sq: Vec<f64>,
    pub shadow_err_n: Vec<u64>,
    pub trajectory: Option<Trajectory>,
}
