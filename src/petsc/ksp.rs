use super::{call, comm_world, cstring, owned_str, Error, Matrix, Result, Session, Vector};
use petsc_sys as sys;
use std::ffi::c_char;
use std::marker::PhantomData;

/// What one Krylov solve did; produced only for a converged solve (a diverged one is an error).
#[derive(Debug, Clone, serde::Serialize)]
pub struct SolveReport {
    pub iterations: usize,
    pub residual_norm: f64,
    /// PETSc's name of the converged reason, e.g. `CONVERGED_RTOL`.
    pub reason: String,
    pub reason_code: i32,
    pub ksp_type: String,
    pub pc_type: String,
    /// Reasons of the inner solves of a fieldsplit preconditioner, by split name.
    pub inner: Vec<(String, String)>,
    /// ||b - A x|| / ||b|| of the answer, computed afresh (NaN where the caller did not).
    pub true_relative_residual: f64,
}

/// A PETSc `KSP` on PETSC_COMM_WORLD.
pub struct Ksp<'s> {
    pub(crate) raw: sys::KSP,
    prefix: String,
    _session: PhantomData<&'s Session>,
}

fn reason_name(code: i32) -> String {
    let table = unsafe { sys::KSPConvergedReasons };
    if table.is_null() || !(-11..=9).contains(&code) {
        return format!("reason {code}");
    }
    owned_str(unsafe { *table.offset(code as isize) })
}

impl<'s> Ksp<'s> {
    /// A KSP whose options are read under `prefix` (empty: no prefix).
    pub fn new(_session: &'s Session, prefix: &str) -> Result<Self> {
        let mut raw: sys::KSP = std::ptr::null_mut();
        call!(KSPCreate(comm_world(), &mut raw))?;
        let ksp = Ksp {
            raw,
            prefix: prefix.to_string(),
            _session: PhantomData,
        };
        if !prefix.is_empty() {
            let p = cstring(prefix)?;
            call!(KSPSetOptionsPrefix(ksp.raw, p.as_ptr()))?;
        }
        Ok(ksp)
    }

    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    pub fn set_operators(&self, amat: &Matrix<'s>, pmat: &Matrix<'s>) -> Result<()> {
        call!(KSPSetOperators(self.raw, amat.raw, pmat.raw))
    }

    /// Reads the solver type, tolerances and preconditioner from the options database.
    pub fn set_from_options(&self) -> Result<()> {
        call!(KSPSetFromOptions(self.raw))
    }

    pub fn set_up(&self) -> Result<()> {
        call!(KSPSetUp(self.raw))
    }

    /// Keeps the preconditioner built at the last set-up when the operators' values change
    /// (KSPSetReusePreconditioner): the Krylov method sees the new matrix, the preconditioner the
    /// old one, until this is switched off again and KSPSetUp rebuilds it.
    pub fn set_reuse_preconditioner(&self, reuse: bool) -> Result<()> {
        call!(KSPSetReusePreconditioner(self.raw, petsc_bool(reuse)))
    }

    pub fn set_initial_guess_nonzero(&self, nonzero: bool) -> Result<()> {
        call!(KSPSetInitialGuessNonzero(self.raw, petsc_bool(nonzero)))
    }

    pub fn ksp_type(&self) -> Result<String> {
        let mut t: sys::KSPType = std::ptr::null();
        call!(KSPGetType(self.raw, &mut t))?;
        Ok(owned_str(t))
    }

    fn pc(&self) -> Result<sys::PC> {
        let mut pc: sys::PC = std::ptr::null_mut();
        call!(KSPGetPC(self.raw, &mut pc))?;
        Ok(pc)
    }

    pub fn pc_type(&self) -> Result<String> {
        let mut t: sys::PCType = std::ptr::null();
        call!(PCGetType(self.pc()?, &mut t))?;
        Ok(owned_str(t))
    }

    /// Whether the preconditioner is a Schur-complement fieldsplit.
    pub fn is_schur_fieldsplit(&self) -> Result<bool> {
        if self.pc_type()? != "fieldsplit" {
            return Ok(false);
        }
        let mut kind: sys::PCCompositeType = 0;
        call!(PCFieldSplitGetType(self.pc()?, &mut kind))?;
        Ok(kind == sys::PC_COMPOSITE_SCHUR)
    }

    /// Names a split of a fieldsplit preconditioner by the global rows it holds, so that its options
    /// are read under `-fieldsplit_NAME_`.
    pub fn set_split(&self, name: &str, rows: &[i32]) -> Result<()> {
        let mut is: sys::IS = std::ptr::null_mut();
        call!(ISCreateGeneral(
            comm_world(),
            rows.len() as sys::PetscInt,
            rows.as_ptr(),
            sys::PETSC_COPY_VALUES,
            &mut is
        ))?;
        let n = cstring(name)?;
        let set = call!(PCFieldSplitSetIS(self.pc()?, n.as_ptr(), is));
        unsafe { sys::ISDestroy(&mut is) };
        set
    }

    /// Gives the Schur-complement preconditioner a matrix, keeping the kind chosen in the options
    /// (`user` uses it; `selfp`, `a11` and `full` ignore it).
    pub fn set_schur_matrix(&self, m: &Matrix<'s>) -> Result<()> {
        let pc = self.pc()?;
        let mut kind: sys::PCFieldSplitSchurPreType = 0;
        let mut current: sys::Mat = std::ptr::null_mut();
        call!(PCFieldSplitGetSchurPre(pc, &mut kind, &mut current))?;
        call!(PCFieldSplitSetSchurPre(pc, kind, m.raw))
    }

    /// The Schur-complement split's preconditioner (after KSPSetUp) and its type; None when the
    /// preconditioner is not a Schur fieldsplit.
    fn schur_pc(&self) -> Result<Option<(sys::PC, String)>> {
        if !self.is_schur_fieldsplit()? {
            return Ok(None);
        }
        let mut n: sys::PetscInt = 0;
        let mut subs: *mut sys::KSP = std::ptr::null_mut();
        call!(PCFieldSplitGetSubKSP(self.pc()?, &mut n, &mut subs))?;
        // The Schur complement's KSP is the last split's.
        let schur = (n > 0).then(|| unsafe { *subs.add(n as usize - 1) });
        call!(softbed_free(subs as *mut _))?;
        let Some(schur) = schur else { return Ok(None) };
        let mut pc: sys::PC = std::ptr::null_mut();
        call!(KSPGetPC(schur, &mut pc))?;
        let mut t: sys::PCType = std::ptr::null();
        call!(PCGetType(pc, &mut t))?;
        Ok(Some((pc, owned_str(t))))
    }

    /// What the Schur-complement preconditioner is (after KSPSetUp).
    fn schur_composite(&self) -> Result<SchurPc> {
        Ok(match self.schur_pc()? {
            Some((pc, kind)) if kind == "composite" => {
                let mut parts: sys::PetscInt = 0;
                call!(PCCompositeGetNumberPC(pc, &mut parts))?;
                SchurPc::Composite(pc, parts as usize)
            }
            Some((_, kind)) => SchurPc::Other(kind),
            None => SchurPc::NotSchur,
        })
    }

    /// The number of parts of the Schur-complement preconditioner when it is composite (after
    /// KSPSetUp), else 0.
    pub fn schur_composite_parts(&self) -> Result<usize> {
        Ok(match self.schur_composite()? {
            SchurPc::Composite(_, parts) => parts,
            _ => 0,
        })
    }

    /// Gives the second preconditioner of a composite Schur-complement preconditioner
    /// (`-fieldsplit_p_pc_type composite`) the operator `m` and sets it up again. Call after
    /// KSPSetUp, and again whenever `m`'s values change.
    pub fn set_schur_composite_operator(&self, m: &Matrix<'s>) -> Result<()> {
        let found = match self.schur_composite()? {
            SchurPc::Composite(pc, parts) if parts >= 2 => {
                let mut sub: sys::PC = std::ptr::null_mut();
                call!(PCCompositeGetPC(pc, 1, &mut sub))?;
                call!(PCSetOperators(sub, m.raw, m.raw))?;
                return call!(PCSetUp(sub));
            }
            SchurPc::Composite(_, parts) => format!("composite with {parts} parts"),
            SchurPc::Other(kind) => kind,
            SchurPc::NotSchur => "not a Schur fieldsplit".into(),
        };
        Err(Error::Usage(format!(
            "-softbed_schur_darcy needs a Schur fieldsplit whose Schur preconditioner is \
             composite with two parts (-fieldsplit_p_pc_type composite \
             -fieldsplit_p_pc_composite_pcs A,B); it is {found}"
        )))
    }

    /// Solves `A x = b`, starting from `x` when the initial guess is marked nonzero.
    /// A negative converged reason is an error naming the reason and the iteration count.
    pub fn solve(&self, b: &Vector<'s>, x: &mut Vector<'s>) -> Result<SolveReport> {
        call!(KSPSolve(self.raw, b.raw, x.raw))?;
        let mut reason: sys::KSPConvergedReason = 0;
        call!(KSPGetConvergedReason(self.raw, &mut reason))?;
        let mut its: sys::PetscInt = 0;
        call!(KSPGetIterationNumber(self.raw, &mut its))?;
        let mut rnorm = 0.0;
        call!(KSPGetResidualNorm(self.raw, &mut rnorm))?;
        if reason < 0 {
            return Err(Error::NotConverged {
                reason: reason_name(reason),
                code: reason,
                iterations: its as usize,
                residual_norm: rnorm,
                prefix: self.prefix.clone(),
            });
        }
        let inner = self.inner_reasons()?;
        Ok(SolveReport {
            iterations: its as usize,
            residual_norm: rnorm,
            reason: reason_name(reason),
            reason_code: reason,
            ksp_type: self.ksp_type()?,
            pc_type: self.pc_type()?,
            inner,
            true_relative_residual: f64::NAN,
        })
    }

    /// The relative and absolute tolerances of the convergence test.
    pub fn tolerances(&self) -> Result<(f64, f64)> {
        let (mut rtol, mut atol, mut dtol) = (0.0, 0.0, 0.0);
        let mut max_it: sys::PetscInt = 0;
        call!(KSPGetTolerances(
            self.raw,
            &mut rtol,
            &mut atol,
            &mut dtol,
            &mut max_it
        ))?;
        Ok((rtol, atol))
    }

    /// Converged reasons of the sub-solves of a fieldsplit preconditioner (empty for other PCs).
    fn inner_reasons(&self) -> Result<Vec<(String, String)>> {
        if self.pc_type()? != "fieldsplit" {
            return Ok(Vec::new());
        }
        let mut n: sys::PetscInt = 0;
        let mut subs: *mut sys::KSP = std::ptr::null_mut();
        call!(PCFieldSplitGetSubKSP(self.pc()?, &mut n, &mut subs))?;
        let mut out = Vec::new();
        for k in 0..n as usize {
            let sub = unsafe { *subs.add(k) };
            let mut reason: sys::KSPConvergedReason = 0;
            call!(KSPGetConvergedReason(sub, &mut reason))?;
            let mut prefix: *const c_char = std::ptr::null();
            call!(KSPGetOptionsPrefix(sub, &mut prefix))?;
            out.push((owned_str(prefix), reason_name(reason)));
            if reason < 0 && reason != sys::KSP_DIVERGED_ITS {
                let mut its: sys::PetscInt = 0;
                call!(KSPGetIterationNumber(sub, &mut its))?;
                unsafe { sys::softbed_free(subs as *mut _) };
                return Err(Error::NotConverged {
                    reason: reason_name(reason),
                    code: reason,
                    iterations: its as usize,
                    residual_norm: f64::NAN,
                    prefix: owned_str(prefix),
                });
            }
        }
        call!(softbed_free(subs as *mut _))?;
        Ok(out)
    }
}

/// The Schur-complement split's preconditioner, as the Darcy hand-over needs to know it.
enum SchurPc {
    /// The preconditioner is not a Schur fieldsplit.
    NotSchur,
    /// Of this other type.
    Other(String),
    /// Composite, with this many parts.
    Composite(sys::PC, usize),
}

/// A Rust bool as PETSc's.
fn petsc_bool(b: bool) -> sys::PetscBool {
    if b {
        sys::PETSC_TRUE
    } else {
        sys::PETSC_FALSE
    }
}

impl Drop for Ksp<'_> {
    fn drop(&mut self) {
        unsafe { sys::KSPDestroy(&mut self.raw) };
    }
}
