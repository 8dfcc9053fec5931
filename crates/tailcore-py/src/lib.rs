//! pyo3 bindings of `tailcore`: extract numpy inputs, run the kernel with the GIL released,
//! convert results, and raise each `tailcore::Error` variant as its `tailwncs.errors` class.
//!
//! This file holds the shared plumbing (error mapping, panic guards, array views) and the module;
//! the bindings live by domain in `kernels`, `sim`, `control_env` and `sched_env`.

use numpy::ndarray::{ArrayView, ArrayViewD, Dimension};
use numpy::PyReadonlyArrayDyn;
use pyo3::prelude::*;
use pyo3::types::PyType;
use tailcore::Error;

mod control_env;
mod kernels;
mod sched_env;
mod sim;

/// Maps a core error onto its Python class, defined in `tailwncs.errors`.
pub(crate) fn to_pyerr(py: Python<'_>, e: Error) -> PyErr {
    if matches!(e, Error::Cancelled) {
        return pyo3::exceptions::PyKeyboardInterrupt::new_err("interrupted");
    }
    let name = match &e {
        Error::InvalidInput { .. } => "InvalidInputError",
        Error::UnknownComponent { .. } => "UnknownComponentError",
        Error::NotPositiveDefinite { .. } => "NotPositiveDefiniteError",
        Error::NotSchurStable { .. } => "NotSchurStableError",
        Error::NoStabilizingSolution { .. } => "NoStabilizingSolutionError",
        Error::Singular { .. } => "SingularMatrixError",
        Error::ResourceLimit { .. } => "ResourceLimitError",
        Error::Cancelled => unreachable!("handled above"),
    };
    let cls = py
        .import("tailwncs.errors")
        .and_then(|m| m.getattr(name))
        .and_then(|c| c.cast_into::<PyType>().map_err(PyErr::from));
    match cls {
        Ok(c) => PyErr::from_type(c, e.to_string()),
        Err(err) => err,
    }
}

/// A core type deserialized from a Python mapping through serde (pythonize): the typed boundary.
/// A failure is the core error of `tailcore::wire::boundary_error`, naming the field's path.
pub(crate) fn from_py<T: serde::de::DeserializeOwned>(
    py: Python<'_>,
    obj: &Bound<'_, PyAny>,
) -> PyResult<T> {
    let mut de = pythonize::Depythonizer::from_object(obj);
    serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let path = e.path().to_string();
        to_pyerr(
            py,
            tailcore::wire::boundary_error(&path, &e.inner().to_string()),
        )
    })
}

fn internal_error(py: Python<'_>, payload: Box<dyn std::any::Any + Send>) -> PyErr {
    let msg = payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".to_string());
    let cls = py
        .import("tailwncs.errors")
        .and_then(|m| m.getattr("InternalError"))
        .and_then(|c| c.cast_into::<PyType>().map_err(PyErr::from));
    match cls {
        Ok(c) => PyErr::from_type(
            c,
            format!("internal error in the Rust core (please report it): {msg}"),
        ),
        Err(err) => err,
    }
}

/// Runs `f` (the GIL released) and turns a panic, which no input should reach, into
/// `tailwncs.InternalError` carrying its message: the last line of defence at the boundary.
pub(crate) fn guarded<T: Send>(py: Python<'_>, f: impl FnOnce() -> T + Send) -> PyResult<T> {
    py.detach(|| std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)))
        .map_err(|payload| internal_error(py, payload))
}

/// Runs the body of a binding with the GIL held and turns a panic into `tailwncs.InternalError`,
/// for the argument handling around the core call (which [`guarded`] covers).
pub(crate) fn no_panic<T>(py: Python<'_>, f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f))
        .unwrap_or_else(|payload| Err(internal_error(py, payload)))
}

/// Runs `f` on a worker thread while this thread, with the GIL released between looks, checks
/// for signals every 50 ms: on Ctrl-C it sets `cancel` (which `f` must honour), waits for `f` to
/// stop and raises the KeyboardInterrupt. Panics become `InternalError` as in [`guarded`].
pub(crate) fn interruptible<T: Send>(
    py: Python<'_>,
    cancel: &std::sync::atomic::AtomicBool,
    f: impl FnOnce() -> T + Send,
) -> PyResult<T> {
    use std::sync::mpsc::{channel, RecvTimeoutError};
    use std::time::Duration;
    std::thread::scope(|scope| {
        // The worker hands its result over a channel, so the wait ends the moment it is done
        // (a sleep-and-look loop added up to its sleep to every call).
        let (tx, rx) = channel();
        scope.spawn(move || {
            let _ = tx.send(std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)));
        });
        let mut rx = Some(rx);
        loop {
            // The receiver is Send but not Sync: move it into the GIL-free closure and back.
            let r = rx.take().expect("receiver present");
            let (got, r) = py.detach(move || (r.recv_timeout(Duration::from_millis(50)), r));
            rx = Some(r);
            match got {
                Ok(Ok(v)) => return Ok(v),
                Ok(Err(payload)) => return Err(internal_error(py, payload)),
                Err(RecvTimeoutError::Timeout) => {
                    if let Err(err) = py.check_signals() {
                        cancel.store(true, std::sync::atomic::Ordering::Relaxed);
                        let r = rx.take().expect("receiver present");
                        py.detach(move || {
                            let _ = r.recv();
                        });
                        return Err(err);
                    }
                }
                Err(RecvTimeoutError::Disconnected) => {
                    return Err(internal_error(
                        py,
                        Box::new("the simulation worker ended without a result"),
                    ))
                }
            }
        }
    })
}

/// Panics inside the guard (tests the last line of defence).
#[pyfunction]
fn _panic_for_test(py: Python<'_>, message: String) -> PyResult<()> {
    guarded(py, move || -> () { panic!("{message}") })
}

pub(crate) trait IntoPy<T> {
    fn py_err(self, py: Python<'_>) -> PyResult<T>;
}

impl<T> IntoPy<T> for Result<T, Error> {
    fn py_err(self, py: Python<'_>) -> PyResult<T> {
        self.map_err(|e| to_pyerr(py, e))
    }
}

pub(crate) fn shape_err(param: &str, expected: &str, shape: &[usize]) -> Error {
    Error::invalid(param, expected.to_string(), format!("shape {shape:?}"))
}

/// `Err(err())` when `bad`: the bindings' shape checks, one line each.
pub(crate) fn fail_if(bad: bool, err: impl FnOnce() -> Error) -> Result<(), Error> {
    if bad {
        Err(err())
    } else {
        Ok(())
    }
}

pub(crate) fn view_nd<'a>(
    name: &str,
    a: &'a PyReadonlyArrayDyn<'_, f64>,
    ndim: usize,
) -> Result<ArrayViewD<'a, f64>, Error> {
    let v = a.as_array();
    if v.ndim() != ndim {
        return Err(shape_err(
            name,
            &format!("a {ndim}-dimensional array"),
            v.shape(),
        ));
    }
    Ok(v)
}

/// A view with a static number of dimensions (fast indexing in the batch loops).
pub(crate) fn view_ix<'a, Dm: Dimension>(
    name: &str,
    a: &'a PyReadonlyArrayDyn<'_, f64>,
    ndim: usize,
) -> Result<ArrayView<'a, f64, Dm>, Error> {
    view_nd(name, a, ndim)?
        .into_dimensionality::<Dm>()
        .map_err(|e| Error::invalid(name, format!("a {ndim}-dimensional array"), e.to_string()))
}

/// The SIMD path of each kernel with more than one build (`tailcore::simd`), after checking
/// `TAILWNCS_SIMD`; raises `InvalidInputError` naming the variable for a value this CPU cannot run.
#[pyfunction]
fn simd_paths(py: Python<'_>) -> PyResult<Vec<(&'static str, String)>> {
    use tailcore::simd::{self, Choice};
    let choice = simd::from_env().py_err(py)?;
    Ok(vec![
        (
            "requested",
            match choice {
                Choice::Auto => "auto".to_string(),
                Choice::Force(l) => l.name().to_string(),
            },
        ),
        (
            "rng",
            simd::level_up_to(simd::Level::Avx512).name().to_string(),
        ),
        (
            "mlp",
            simd::level_up_to(simd::Level::Avx512).name().to_string(),
        ),
        (
            "voi",
            tailcore::scheduler::voi::tail_moments_level()
                .name()
                .to_string(),
        ),
        (
            "arima_lanes",
            tailcore::arima::Lanes::best().name().to_string(),
        ),
    ])
}

/// The core's tables of names (`tailcore::config::names`): schedulers, predictors, plants, ...,
/// every list Python, the command line and error messages show; and the predictors the training
/// environments run (`tailcore::information`).
#[pyfunction]
fn names() -> Vec<(&'static str, Vec<&'static str>)> {
    let mut names = tailcore::config::names();
    let training = tailcore::information::TRAINING_PREDICTORS;
    names.push((
        "training_predictor",
        training.iter().map(|k| k.name()).collect(),
    ));
    names
}

/// The core's limits and sizes (`tailcore::config::limits`), by name.
#[pyfunction]
fn limits() -> Vec<(&'static str, u64)> {
    tailcore::config::limits()
        .into_iter()
        .map(|(k, v)| (k, u64::try_from(v).expect("every limit fits in 64 bits")))
        .collect()
}

#[pymodule]
fn _tailcore(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(_panic_for_test, m)?)?;
    m.add_function(wrap_pyfunction!(simd_paths, m)?)?;
    m.add_function(wrap_pyfunction!(names, m)?)?;
    m.add_function(wrap_pyfunction!(limits, m)?)?;
    kernels::register(m)?;
    sim::register(m)?;
    control_env::register(m)?;
    sched_env::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    // The floor of the linear-Gaussian policy's standard deviation (policy.rs), one constant.
    m.add("GAUSSIAN_STD_EPS", tailcore::policy::GAUSSIAN_STD_EPS)?;
    Ok(())
}
