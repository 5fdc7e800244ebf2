//! MPI collectives over PETSC_COMM_WORLD. They are reached only through a [`Comm`], which only
//! a [`Session`] makes: no collective runs before PETSc is initialised, and a caller shows by its
//! arguments that it takes part in one.

use super::{check, rank, size, sys, Error, Result, Session};
use std::ops::Range;
use std::os::raw::c_int;

/// The ranks of PETSC_COMM_WORLD, for collective calls (every rank must make the same calls in
/// the same order).
#[derive(Debug, Clone, Copy)]
pub struct Comm {
    _made_by_a_session: (),
}

impl Session {
    /// The ranks, for collective calls.
    pub fn comm(&self) -> Comm {
        Comm {
            _made_by_a_session: (),
        }
    }
}

impl Comm {
    /// Whether `flag` is true on any rank (collective: every rank must call it, in the same order).
    pub fn any_rank(&self, flag: bool) -> Result<bool> {
        let mut any: c_int = 0;
        check(
            unsafe { sys::softbed_any_rank(c_int::from(flag), &mut any) },
            "MPI_Allreduce",
        )?;
        Ok(any != 0)
    }

    /// The largest `x` over the ranks (collective).
    pub fn max_over_ranks(&self, x: f64) -> Result<f64> {
        let mut max = x;
        check(
            unsafe { sys::softbed_max_over_ranks(x, &mut max) },
            "MPI_Allreduce",
        )?;
        Ok(max)
    }

    /// Every entry of `x` replaced by its sum, largest or smallest value over the ranks (collective).
    pub fn reduce_over_ranks(&self, x: &mut [f64], op: Reduce) -> Result<()> {
        let n = c_int::try_from(x.len())
            .map_err(|_| Error::Usage(format!("reduce_over_ranks: {} values", x.len())))?;
        check(
            unsafe { sys::softbed_allreduce_doubles(x.as_mut_ptr(), n, op as c_int) },
            "MPI_Allreduce",
        )
    }

    /// Every rank's `send`, concatenated in rank order, on every rank (collective); `counts` holds
    /// the length of every rank's part, this rank's being `send.len()`.
    pub fn all_gather(&self, send: &[f64], counts: &[usize]) -> Result<Vec<f64>> {
        let mut recv = vec![0.0; counts.iter().sum()];
        self.all_gather_into(send, counts, &mut recv)?;
        Ok(recv)
    }

    /// As [`all_gather_into`], but only rank 0 receives (`recv` is read there alone; the others may
    /// pass an empty one).
    pub fn gather_to_root_into(
        &self,
        send: &[f64],
        counts: &[usize],
        recv: &mut [f64],
    ) -> Result<()> {
        gather_doubles(send, counts, recv, true)
    }

    /// As [`all_gather`], into `recv` (of the counts' total length).
    pub fn all_gather_into(&self, send: &[f64], counts: &[usize], recv: &mut [f64]) -> Result<()> {
        gather_doubles(send, counts, recv, false)
    }

    /// Rows of `width` values, rank r owning rows `owners[r]` (one run after another, in rank order)
    /// and asking for rows `windows[r]` (a run): this rank's window from `own`, its own rows
    /// (collective, MPI_Alltoallv; each rank sends another only the rows of its window it owns).
    pub fn exchange_rows(
        &self,
        width: usize,
        owners: &[Range<usize>],
        windows: &[Range<usize>],
        own: &[f64],
    ) -> Result<Vec<f64>> {
        let me = rank();
        if owners.len() != size()
            || windows.len() != size()
            || own.len() != width * owners[me].len()
        {
            return Err(Error::Usage(format!(
                "exchange_rows: {} owners and {} windows for {} ranks, {} values for {} own rows of {width}",
                owners.len(),
                windows.len(),
                size(),
                own.len(),
                owners.get(me).map_or(0, |o| o.len())
            )));
        }
        let overlap = |a: &Range<usize>, b: &Range<usize>| {
            a.start.max(b.start)..a.end.min(b.end).max(a.start.max(b.start))
        };
        let to_int = |n: usize| {
            c_int::try_from(n).map_err(|_| Error::Usage(format!("exchange_rows: {n} values")))
        };
        // To rank r: the rows of its window this rank owns; from r: the rows of this window r owns.
        // This rank's own rows are not sent but copied into their place between the others'.
        let (mut send_counts, mut send_displs) = (Vec::new(), Vec::new());
        let (mut recv_counts, mut recv_displs) = (Vec::new(), Vec::new());
        let mut send = Vec::new();
        let mut received = 0usize;
        let mut own_at = 0..0;
        for r in 0..size() {
            let out = overlap(&owners[me], &windows[r]);
            let inn = overlap(&owners[r], &windows[me]);
            send_displs.push(to_int(send.len())?);
            recv_displs.push(to_int(received)?);
            if r == me {
                send_counts.push(0);
                recv_counts.push(0);
                let first = width * (inn.start - owners[me].start);
                own_at = first..first + width * inn.len();
                received += width * inn.len();
                continue;
            }
            send_counts.push(to_int(width * out.len())?);
            if !out.is_empty() {
                let first = width * (out.start - owners[me].start);
                send.extend_from_slice(&own[first..first + width * out.len()]);
            }
            recv_counts.push(to_int(width * inn.len())?);
            received += width * inn.len();
        }
        if received != width * windows[me].len() {
            return Err(Error::Usage(format!(
                "exchange_rows: the owners' rows cover {} of the window's {}",
                received / width.max(1),
                windows[me].len()
            )));
        }
        let mut recv = vec![0.0; received];
        check(
            unsafe {
                sys::softbed_alltoallv_doubles(
                    send.as_ptr(),
                    send_counts.as_ptr(),
                    send_displs.as_ptr(),
                    recv.as_mut_ptr(),
                    recv_counts.as_ptr(),
                    recv_displs.as_ptr(),
                )
            },
            "MPI_Alltoallv",
        )?;
        let gap = recv_displs[me] as usize;
        recv[gap..gap + own_at.len()].copy_from_slice(&own[own_at]);
        Ok(recv)
    }
}

/// How [`reduce_over_ranks`] combines the ranks' values.
#[derive(Debug, Clone, Copy)]
pub enum Reduce {
    Sum = 0,
    Max = 1,
    Min = 2,
}

/// MPI_Allgatherv, or with `to_root` MPI_Gatherv to rank 0, of doubles.
fn gather_doubles(send: &[f64], counts: &[usize], recv: &mut [f64], to_root: bool) -> Result<()> {
    let receives = !to_root || rank() == 0;
    let what = if to_root {
        "gather to rank 0"
    } else {
        "all_gather"
    };
    if counts.len() != size()
        || counts.get(rank()) != Some(&send.len())
        || (receives && counts.iter().sum::<usize>() != recv.len())
    {
        return Err(Error::Usage(format!(
            "{what}: {} counts for {} ranks, this rank's {:?} for {} values, {} to receive",
            counts.len(),
            size(),
            counts.get(rank()),
            send.len(),
            recv.len()
        )));
    }
    let to_int = |n: usize| {
        c_int::try_from(n).map_err(|_| Error::Usage(format!("{what}: {n} values per rank")))
    };
    let counts: Vec<c_int> = counts.iter().map(|&n| to_int(n)).collect::<Result<_>>()?;
    let mut displs = Vec::with_capacity(counts.len());
    let mut total: c_int = 0;
    for &n in &counts {
        displs.push(total);
        total = total
            .checked_add(n)
            .ok_or_else(|| Error::Usage(format!("{what}: more than 2^31 values")))?;
    }
    let (send_ptr, n, recv_ptr) = (send.as_ptr(), to_int(send.len())?, recv.as_mut_ptr());
    let (counts, displs) = (counts.as_ptr(), displs.as_ptr());
    if to_root {
        check(
            unsafe { sys::softbed_gather_doubles(send_ptr, n, recv_ptr, counts, displs) },
            "MPI_Gatherv",
        )
    } else {
        check(
            unsafe { sys::softbed_allgather_doubles(send_ptr, n, recv_ptr, counts, displs) },
            "MPI_Allgatherv",
        )
    }
}
