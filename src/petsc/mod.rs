//! The safe layer over `petsc-sys`: the only module of softbed with `unsafe` code.
//!
//! PETSc is initialised once per process and is not thread-safe, so every use goes through a
//! [`Session`], a guard on one process-wide lock. Every PETSc object borrows the session it was made
//! in, so none outlives the lock. Every return code becomes a [`Result`]; a PETSc error carries the
//! code, the call and PETSc's own message (captured by an error handler pushed at start-up).

mod comm;
mod error;
mod ksp;
mod matrix;
mod options;
mod partition;
mod saddle;
mod vector;

pub use comm::{Comm, Reduce};
pub use error::{Error, Result, TOO_LARGE};
pub use ksp::{Ksp, SolveReport};
pub use matrix::{Matrix, SparseRows};
pub use options::Options;
pub use partition::Partition;
pub use saddle::{SaddlePointSolver, SaddlePointSystem, SolverSetup};
pub use vector::{Gather, Vector};

use petsc_sys as sys;
use std::cell::RefCell;
use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::path::Path;
use std::sync::{Mutex, MutexGuard};

/// Turns a PETSc return code into a `Result`, naming the call.
macro_rules! call {
    ($fn:ident ( $($arg:expr),* $(,)? )) => {
        $crate::petsc::check(
            #[allow(unused_unsafe)]
            unsafe { petsc_sys::$fn($($arg),*) },
            stringify!($fn),
        )
    };
}
pub(crate) use call;

#[derive(Debug, PartialEq, Eq, Clone, Copy)]
enum State {
    Fresh,
    Running,
    Finalized,
}

static LOCK: Mutex<State> = Mutex::new(State::Fresh);

thread_local! {
    /// The message of the error PETSc raised last on this thread, set by [`error_handler`].
    static LAST_ERROR: RefCell<Option<String>> = const { RefCell::new(None) };
}

/// Exclusive use of PETSc for as long as it lives.
pub struct Session {
    _guard: MutexGuard<'static, State>,
}

fn lock() -> MutexGuard<'static, State> {
    // A panic while holding the lock leaves PETSc usable: the state itself is a plain enum.
    LOCK.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Refuses an `-options_file` among the PETSc options `args` that names no file (PETSc would
/// report it with its whole error trace).
pub fn check_options_files(args: &[String]) -> Result<()> {
    for pair in args.windows(2) {
        if pair[0] == "-options_file" && !Path::new(&pair[1]).is_file() {
            return Err(Error::Usage(format!(
                "-options_file {}: no such file (PETSc options after `--`)",
                pair[1]
            )));
        }
    }
    if args.last().is_some_and(|a| a == "-options_file") {
        return Err(Error::Usage(
            "-options_file needs a file after it (PETSc options after `--`)".into(),
        ));
    }
    Ok(())
}

/// Initialises PETSc with the program's PETSc options, before any [`Session`] is taken.
///
/// `options_file` is read first, then `PETSC_OPTIONS`, then `args` (which may hold `-options_file`);
/// a later value wins. This is PETSc's own order for the `file` argument of `PetscInitialize`.
pub fn initialize(args: &[String], options_file: Option<&Path>) -> Result<()> {
    let mut state = lock();
    match *state {
        State::Running => {
            return Err(Error::Usage(
                "PETSc is already initialised in this process".into(),
            ))
        }
        State::Finalized => {
            return Err(Error::Usage(
                "PETSc was finalised; it cannot start again".into(),
            ))
        }
        State::Fresh => {}
    }
    check_options_files(args)?;
    let mut argv: Vec<*mut c_char> = std::iter::once("softbed".to_string())
        .chain(args.iter().cloned())
        .map(|a| CString::new(a).map(|c| c.into_raw()))
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| Error::Usage("a PETSc option contains a NUL byte".into()))?;
    argv.push(std::ptr::null_mut());
    // PETSc keeps argv for the life of the process (PetscGetArgs), so it is leaked on purpose.
    let argv: &'static mut [*mut c_char] = Box::leak(argv.into_boxed_slice());
    let mut argc = (argv.len() - 1) as c_int;
    let mut argv_ptr = argv.as_mut_ptr();
    let file = match options_file {
        Some(p) => Some(
            CString::new(p.to_string_lossy().as_bytes())
                .map_err(|_| Error::Usage("options file path".into()))?,
        ),
        None => None,
    };
    let file_ptr = file.as_ref().map_or(std::ptr::null(), |f| f.as_ptr());
    let code =
        unsafe { sys::PetscInitialize(&mut argc, &mut argv_ptr, file_ptr, std::ptr::null()) };
    if code != 0 {
        return Err(Error::Petsc {
            code,
            call: "PetscInitialize",
            message: describe(code),
        });
    }
    check(
        unsafe { sys::PetscPushErrorHandler(Some(error_handler), std::ptr::null_mut()) },
        "PetscPushErrorHandler",
    )?;
    let mut r: c_int = 0;
    check(
        unsafe { sys::MPI_Comm_rank(comm_world(), &mut r) },
        "MPI_Comm_rank",
    )?;
    RANK.store(r as usize, std::sync::atomic::Ordering::Relaxed);
    check(
        unsafe { sys::MPI_Comm_size(comm_world(), &mut r) },
        "MPI_Comm_size",
    )?;
    SIZE.store(r as usize, std::sync::atomic::Ordering::Relaxed);
    *state = State::Running;
    Ok(())
}

impl Session {
    /// Takes the process-wide lock, initialising PETSc without options if nobody has yet.
    pub fn get() -> Result<Session> {
        {
            let state = lock();
            if *state == State::Fresh {
                drop(state);
                // Another thread may have won the race; that is fine.
                match initialize(&[], None) {
                    Ok(()) | Err(Error::Usage(_)) => {}
                    Err(e) => return Err(e),
                }
            }
        }
        let guard = lock();
        if *guard != State::Running {
            return Err(Error::Usage("PETSc has been finalised".into()));
        }
        Ok(Session { _guard: guard })
    }

    /// The options database of this process.
    pub fn options(&self) -> Options<'_> {
        Options::new(self)
    }
}

/// This process's rank in PETSC_COMM_WORLD (0 before initialisation): the rank that prints and
/// writes files. Set once by [`initialize`]; reading it takes no lock.
pub fn rank() -> usize {
    RANK.load(std::sync::atomic::Ordering::Relaxed)
}

/// The number of ranks in PETSC_COMM_WORLD (1 before initialisation).
pub fn size() -> usize {
    SIZE.load(std::sync::atomic::Ordering::Relaxed)
}

/// Ends every rank of the job with `code` (MPI_Abort): the way out of an error met on one rank
/// while the others wait in a collective call.
pub fn abort(code: i32) -> ! {
    unsafe { sys::softbed_abort(code) };
    std::process::exit(code)
}

static RANK: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
static SIZE: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(1);

/// Finalises PETSc (once, at the end of `main`). Later sessions fail.
pub fn finalize() -> Result<()> {
    let mut state = lock();
    if *state == State::Running {
        *state = State::Finalized;
        check(unsafe { sys::PetscFinalize() }, "PetscFinalize")?;
    }
    Ok(())
}

pub(crate) fn comm_world() -> sys::MPI_Comm {
    unsafe { sys::softbed_comm_world() }
}

/// Error handler pushed at initialisation: remembers the first message of an error's traceback and
/// keeps PETSc from printing it, so that the caller reports it once, as a `Result`.
unsafe extern "C" fn error_handler(
    _comm: sys::MPI_Comm,
    line: c_int,
    func: *const c_char,
    file: *const c_char,
    code: sys::PetscErrorCode,
    kind: sys::PetscErrorType,
    mess: *const c_char,
    _ctx: *mut c_void,
) -> sys::PetscErrorCode {
    let text = |p: *const c_char| {
        if p.is_null() {
            String::new()
        } else {
            CStr::from_ptr(p).to_string_lossy().into_owned()
        }
    };
    if kind == sys::PETSC_ERROR_INITIAL {
        let message = text(mess);
        let message = if message.trim().is_empty() {
            describe(code)
        } else {
            message.trim().to_string()
        };
        let at = format!("{} ({}:{})", text(func), text(file), line);
        LAST_ERROR.with(|e| *e.borrow_mut() = Some(format!("{message} [in {at}]")));
    }
    code
}

/// PETSc's generic text for an error code.
fn describe(code: c_int) -> String {
    let mut text: *const c_char = std::ptr::null();
    unsafe { sys::PetscErrorMessage(code, &mut text, std::ptr::null_mut()) };
    if text.is_null() {
        format!("PETSc error {code}")
    } else {
        unsafe { CStr::from_ptr(text) }
            .to_string_lossy()
            .into_owned()
    }
}

/// Converts a return code; the message is the one PETSc raised, if the handler caught it.
pub(crate) fn check(code: c_int, call: &'static str) -> Result<()> {
    if code == 0 {
        return Ok(());
    }
    let message = LAST_ERROR
        .with(|e| e.borrow_mut().take())
        .unwrap_or_else(|| describe(code));
    Err(Error::Petsc {
        code,
        call,
        message,
    })
}

/// Versions of PETSc, hypre and MPI, as linked.
pub struct Versions {
    pub petsc: String,
    pub hypre: String,
    pub mpi: String,
}

pub fn versions() -> Versions {
    let mut buf = vec![0 as c_char; 512];
    unsafe { sys::PetscGetVersion(buf.as_mut_ptr(), buf.len()) };
    let petsc = unsafe { CStr::from_ptr(buf.as_ptr()) }
        .to_string_lossy()
        .into_owned();
    let hypre = unsafe { CStr::from_ptr(sys::softbed_hypre_version()) }
        .to_string_lossy()
        .into_owned();
    let mut mbuf = vec![0 as c_char; 512];
    let mpi = if unsafe { sys::softbed_mpi_library_version(mbuf.as_mut_ptr(), mbuf.len() as c_int) }
        == 0
    {
        let s = unsafe { CStr::from_ptr(mbuf.as_ptr()) }
            .to_string_lossy()
            .into_owned();
        s.split([',', '\n']).next().unwrap_or("").trim().to_string()
    } else {
        "unknown".into()
    };
    Versions { petsc, hypre, mpi }
}

pub(crate) fn cstring(s: &str) -> Result<CString> {
    CString::new(s)
        .map_err(|_| Error::Usage(format!("string passed to PETSc contains a NUL byte: {s:?}")))
}

pub(crate) fn owned_str(p: *const c_char) -> String {
    if p.is_null() {
        String::new()
    } else {
        unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
    }
}

/// External packages PETSc was configured with (hypre, mumps, ...).
pub fn external_packages() -> String {
    owned_str(unsafe { sys::softbed_external_packages() })
        .trim()
        .to_string()
}
