use super::{call, comm_world, Result, Session};
use petsc_sys as sys;
use std::marker::PhantomData;

/// A PETSc `Vec` on PETSC_COMM_WORLD; this process owns rows `first..first + local_len`.
pub struct Vector<'s> {
    pub(crate) raw: sys::Vec,
    _session: PhantomData<&'s Session>,
}

impl<'s> Vector<'s> {
    /// A vector with `local` rows on this process (the global size is the sum over ranks).
    pub fn new(_session: &'s Session, local: usize) -> Result<Self> {
        let mut raw: sys::Vec = std::ptr::null_mut();
        call!(VecCreate(comm_world(), &mut raw))?;
        let v = Vector {
            raw,
            _session: PhantomData,
        };
        call!(VecSetSizes(v.raw, local as sys::PetscInt, unsafe {
            sys::softbed_petsc_decide()
        }))?;
        call!(VecSetFromOptions(v.raw))?;
        Ok(v)
    }

    /// A vector holding `values` as this process's rows.
    pub fn from_slice(session: &'s Session, values: &[f64]) -> Result<Self> {
        let mut v = Vector::new(session, values.len())?;
        v.copy_from(values)?;
        Ok(v)
    }

    pub fn local_len(&self) -> Result<usize> {
        let mut n: sys::PetscInt = 0;
        call!(VecGetLocalSize(self.raw, &mut n))?;
        Ok(n as usize)
    }

    /// Overwrites this process's rows with `values`.
    pub fn copy_from(&mut self, values: &[f64]) -> Result<()> {
        let n = self.local_len()?;
        if n != values.len() {
            return Err(super::Error::Usage(format!(
                "vector has {n} local rows, {} values given",
                values.len()
            )));
        }
        let mut ptr: *mut f64 = std::ptr::null_mut();
        call!(VecGetArray(self.raw, &mut ptr))?;
        unsafe { std::slice::from_raw_parts_mut(ptr, n) }.copy_from_slice(values);
        call!(VecRestoreArray(self.raw, &mut ptr))
    }

    /// A copy of this process's rows.
    pub fn to_vec(&self) -> Result<Vec<f64>> {
        let n = self.local_len()?;
        let mut ptr: *const f64 = std::ptr::null();
        call!(VecGetArrayRead(self.raw, &mut ptr))?;
        let out = unsafe { std::slice::from_raw_parts(ptr, n) }.to_vec();
        call!(VecRestoreArrayRead(self.raw, &mut ptr))?;
        Ok(out)
    }

    /// `self = alpha self + x` (VecAYPX).
    pub fn aypx(&mut self, alpha: f64, x: &Vector<'s>) -> Result<()> {
        call!(VecAYPX(self.raw, alpha, x.raw))
    }

    pub fn norm2(&self) -> Result<f64> {
        let mut n = 0.0;
        call!(VecNorm(self.raw, sys::NORM_2, &mut n))?;
        Ok(n)
    }
}

/// Gathers a distributed vector into a full copy on every rank (PETSc's scatter to all), so that
/// the fields, which every rank holds whole, see the whole solution.
pub struct Gather<'s> {
    scatter: sys::VecScatter,
    full: sys::Vec,
    _session: PhantomData<&'s Session>,
}

impl<'s> Gather<'s> {
    /// A gather for vectors laid out like `like`.
    pub fn new(_session: &'s Session, like: &Vector<'s>) -> Result<Self> {
        let mut g = Gather {
            scatter: std::ptr::null_mut(),
            full: std::ptr::null_mut(),
            _session: PhantomData,
        };
        call!(VecScatterCreateToAll(like.raw, &mut g.scatter, &mut g.full))?;
        Ok(g)
    }

    /// Every row of `v`, on every rank (collective).
    pub fn all(&self, v: &Vector<'s>) -> Result<Vec<f64>> {
        let (from, to) = (v.raw, self.full);
        let (insert, forward) = (sys::INSERT_VALUES, sys::SCATTER_FORWARD);
        call!(VecScatterBegin(self.scatter, from, to, insert, forward))?;
        call!(VecScatterEnd(self.scatter, from, to, insert, forward))?;
        let mut n: sys::PetscInt = 0;
        call!(VecGetLocalSize(self.full, &mut n))?;
        let mut ptr: *const f64 = std::ptr::null();
        call!(VecGetArrayRead(self.full, &mut ptr))?;
        let out = unsafe { std::slice::from_raw_parts(ptr, n as usize) }.to_vec();
        call!(VecRestoreArrayRead(self.full, &mut ptr))?;
        Ok(out)
    }
}

impl Drop for Gather<'_> {
    fn drop(&mut self) {
        unsafe {
            sys::VecScatterDestroy(&mut self.scatter);
            sys::VecDestroy(&mut self.full);
        }
    }
}

impl Drop for Vector<'_> {
    fn drop(&mut self) {
        unsafe { sys::VecDestroy(&mut self.raw) };
    }
}
