use super::{call, comm_world, Error, Result, Session, Vector};
use petsc_sys as sys;
use std::marker::PhantomData;

/// Rows of a sparse matrix in compressed-row form, built in Rust before PETSc sees them.
///
/// Entries of a row are kept sorted by column with duplicates summed, so the row lengths are the
/// exact preallocation of the PETSc matrix.
#[derive(Debug, Clone, Default)]
pub struct SparseRows {
    pub row_start: Vec<usize>,
    pub cols: Vec<i32>,
    pub vals: Vec<f64>,
}

impl SparseRows {
    pub fn with_capacity(rows: usize, entries: usize) -> Self {
        let mut row_start = Vec::with_capacity(rows + 1);
        row_start.push(0);
        SparseRows {
            row_start,
            cols: Vec::with_capacity(entries),
            vals: Vec::with_capacity(entries),
        }
    }

    /// `with_capacity`, or the number of bytes it could not allocate.
    pub fn try_with_capacity(rows: usize, entries: usize) -> std::result::Result<Self, usize> {
        let bytes = (rows + 1) * std::mem::size_of::<usize>()
            + entries * (std::mem::size_of::<i32>() + std::mem::size_of::<f64>());
        let mut s = SparseRows::default();
        s.row_start.try_reserve_exact(rows + 1).map_err(|_| bytes)?;
        s.cols.try_reserve_exact(entries).map_err(|_| bytes)?;
        s.vals.try_reserve_exact(entries).map_err(|_| bytes)?;
        s.row_start.push(0);
        Ok(s)
    }

    pub fn rows(&self) -> usize {
        self.row_start.len() - 1
    }

    /// Appends one row from `(column, value)` pairs in any order; repeated columns are summed.
    pub fn push_row(&mut self, entries: &mut [(usize, f64)]) {
        entries.sort_unstable_by_key(|e| e.0);
        let mut last: Option<usize> = None;
        for &(c, v) in entries.iter() {
            if last == Some(c) {
                *self.vals.last_mut().unwrap() += v;
            } else {
                self.cols.push(c as i32);
                self.vals.push(v);
                last = Some(c);
            }
        }
        self.row_start.push(self.cols.len());
    }

    /// Rows `range` (global column numbers kept): one rank's part of a matrix assembled in full.
    pub fn slice(&self, range: std::ops::Range<usize>) -> SparseRows {
        let (a, b) = (self.row_start[range.start], self.row_start[range.end]);
        SparseRows {
            row_start: self.row_start[range.start..=range.end]
                .iter()
                .map(|&s| s - a)
                .collect(),
            cols: self.cols[a..b].to_vec(),
            vals: self.vals[a..b].to_vec(),
        }
    }

    pub fn row(&self, r: usize) -> (&[i32], &[f64]) {
        let (a, b) = (self.row_start[r], self.row_start[r + 1]);
        (&self.cols[a..b], &self.vals[a..b])
    }

    /// `y = A x` in Rust, for checks that need no PETSc.
    pub fn mul(&self, x: &[f64]) -> Vec<f64> {
        (0..self.rows())
            .map(|r| {
                let (c, v) = self.row(r);
                c.iter().zip(v).map(|(&c, &v)| v * x[c as usize]).sum()
            })
            .collect()
    }

    /// The product with `x`, which holds the unknowns from global column `first` on: every
    /// column these rows reference must lie within it.
    pub fn mul_window(&self, x: &[f64], first: usize) -> Vec<f64> {
        (0..self.rows())
            .map(|r| {
                let (c, v) = self.row(r);
                c.iter()
                    .zip(v)
                    .map(|(&c, &v)| v * x[c as usize - first])
                    .sum()
            })
            .collect()
    }

    /// Largest |A_ij - A_ji| relative to the largest |A_ij|: zero for a symmetric assembly.
    pub fn asymmetry(&self) -> f64 {
        let mut scale = 0.0f64;
        let mut worst = 0.0f64;
        for r in 0..self.rows() {
            let (cols, vals) = self.row(r);
            for (&c, &v) in cols.iter().zip(vals) {
                scale = scale.max(v.abs());
                let (tc, tv) = self.row(c as usize);
                let t = tc.binary_search(&(r as i32)).map(|k| tv[k]).unwrap_or(0.0);
                worst = worst.max((v - t).abs());
            }
        }
        if scale == 0.0 {
            0.0
        } else {
            worst / scale
        }
    }
}

/// A PETSc AIJ matrix on PETSC_COMM_WORLD with exact preallocation.
pub struct Matrix<'s> {
    pub(crate) raw: sys::Mat,
    first_row: usize,
    _session: PhantomData<&'s Session>,
}

impl<'s> Matrix<'s> {
    /// A square AIJ matrix holding `rows` as this process's rows, starting at global row `first_row`.
    pub fn from_rows(_session: &'s Session, rows: &SparseRows, first_row: usize) -> Result<Self> {
        let n = rows.rows();
        let mut raw: sys::Mat = std::ptr::null_mut();
        call!(MatCreate(comm_world(), &mut raw))?;
        let m = Matrix {
            raw,
            first_row,
            _session: PhantomData,
        };
        let decide = unsafe { sys::softbed_petsc_decide() };
        call!(MatSetSizes(
            m.raw,
            n as sys::PetscInt,
            n as sys::PetscInt,
            decide,
            decide
        ))?;
        call!(MatSetType(m.raw, sys::MATAIJ.as_ptr() as *const _))?;
        let (lo, hi) = (first_row as i32, (first_row + n) as i32);
        let mut diag = vec![0 as sys::PetscInt; n];
        let mut off = vec![0 as sys::PetscInt; n];
        let mut total = vec![0 as sys::PetscInt; n];
        for r in 0..n {
            let (cols, _) = rows.row(r);
            for &c in cols {
                if (lo..hi).contains(&c) {
                    diag[r] += 1
                } else {
                    off[r] += 1
                }
            }
            total[r] = diag[r] + off[r];
        }
        call!(MatSeqAIJSetPreallocation(m.raw, 0, total.as_ptr()))?;
        call!(MatMPIAIJSetPreallocation(
            m.raw,
            0,
            diag.as_ptr(),
            0,
            off.as_ptr()
        ))?;
        // The preallocation is exact: any entry outside it is a bug, not a reason to reallocate.
        call!(MatSetOption(
            m.raw,
            sys::MAT_NEW_NONZERO_ALLOCATION_ERR,
            sys::PETSC_TRUE
        ))?;
        m.set_values(rows)?;
        Ok(m)
    }

    /// Overwrites the values of this process's rows (same pattern as at creation) and assembles.
    pub fn set_values(&self, rows: &SparseRows) -> Result<()> {
        for r in 0..rows.rows() {
            let (cols, vals) = rows.row(r);
            let row = (self.first_row + r) as sys::PetscInt;
            call!(MatSetValues(
                self.raw,
                1,
                &row,
                cols.len() as sys::PetscInt,
                cols.as_ptr(),
                vals.as_ptr(),
                sys::INSERT_VALUES
            ))?;
        }
        call!(MatAssemblyBegin(self.raw, sys::MAT_FINAL_ASSEMBLY))?;
        call!(MatAssemblyEnd(self.raw, sys::MAT_FINAL_ASSEMBLY))
    }

    /// Attaches the null space spanned by `basis` (this process's rows of it; normalised here over
    /// all ranks), e.g. the constant pressure.
    pub fn set_null_space(&self, session: &'s Session, basis: &[f64]) -> Result<()> {
        let v = Vector::from_slice(session, basis)?;
        let mut norm = 0.0;
        call!(VecNormalize(v.raw, &mut norm))?;
        if norm == 0.0 {
            return Err(Error::Usage("null-space vector is zero".into()));
        }
        let mut ns: sys::MatNullSpace = std::ptr::null_mut();
        call!(MatNullSpaceCreate(
            comm_world(),
            sys::PETSC_FALSE,
            1,
            &v.raw,
            &mut ns
        ))?;
        let set = call!(MatSetNullSpace(self.raw, ns));
        unsafe { sys::MatNullSpaceDestroy(&mut ns) };
        set
    }

    /// `y = A x`.
    pub fn mult(&self, x: &Vector<'s>, y: &mut Vector<'s>) -> Result<()> {
        call!(MatMult(self.raw, x.raw, y.raw))
    }
}

impl Drop for Matrix<'_> {
    fn drop(&mut self) {
        unsafe { sys::MatDestroy(&mut self.raw) };
    }
}

#[cfg(test)]
mod tests {
    use super::SparseRows;

    #[test]
    fn a_slice_keeps_its_rows_and_global_columns() {
        let mut a = SparseRows::with_capacity(4, 8);
        for r in 0..4usize {
            a.push_row(&mut [(r, 2.0), ((r + 1) % 4, -1.0), ((r + 3) % 4, -1.0)]);
        }
        let s = a.slice(1..3);
        assert_eq!(s.rows(), 2);
        for k in 0..2 {
            assert_eq!(s.row(k), a.row(k + 1));
        }
        assert_eq!(a.slice(0..4).row_start, a.row_start);
    }
}
