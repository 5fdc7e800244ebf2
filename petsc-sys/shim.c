#include "shim.h"
#include <string.h>
#if defined(PETSC_HAVE_HYPRE) && defined(__has_include)
#if __has_include(<HYPRE_config.h>)
#include <HYPRE_config.h>
#endif
#endif

MPI_Comm softbed_comm_world(void) { return PETSC_COMM_WORLD; }
MPI_Comm softbed_comm_self(void) { return PETSC_COMM_SELF; }

const char *softbed_hypre_version(void)
{
#if defined(PETSC_HAVE_HYPRE) && defined(HYPRE_RELEASE_VERSION)
  return HYPRE_RELEASE_VERSION;
#else
  return "none";
#endif
}

int softbed_mpi_library_version(char *buf, int len)
{
  char version[MPI_MAX_LIBRARY_VERSION_STRING];
  int  n = 0;
  int  err = MPI_Get_library_version(version, &n);
  if (err != MPI_SUCCESS) return err;
  if (len > 0) {
    strncpy(buf, version, (size_t)len - 1);
    buf[len - 1] = '\0';
  }
  return 0;
}

PetscInt softbed_petsc_decide(void) { return PETSC_DECIDE; }
PetscReal softbed_petsc_default_real(void) { return (PetscReal)PETSC_DEFAULT; }

PetscErrorCode softbed_free(void *p) { return PetscFree(p); }

int softbed_any_rank(int flag, int *any)
{
  return MPI_Allreduce(&flag, any, 1, MPI_INT, MPI_LOR, PETSC_COMM_WORLD);
}

const char *softbed_external_packages(void)
{
  return ""
#if defined(PETSC_HAVE_HYPRE)
         "hypre "
#endif
#if defined(PETSC_HAVE_MUMPS)
         "mumps "
#endif
#if defined(PETSC_HAVE_SUPERLU)
         "superlu "
#endif
#if defined(PETSC_HAVE_SUPERLU_DIST)
         "superlu_dist "
#endif
#if defined(PETSC_HAVE_SUITESPARSE)
         "suitesparse "
#endif
#if defined(PETSC_HAVE_HDF5)
         "hdf5 "
#endif
    ;
}

void softbed_abort(int code) { MPI_Abort(PETSC_COMM_WORLD, code); }

int softbed_max_over_ranks(double x, double *max)
{
  return MPI_Allreduce(&x, max, 1, MPI_DOUBLE, MPI_MAX, PETSC_COMM_WORLD);
}

int softbed_allreduce_doubles(double *x, int n, int op)
{
  MPI_Op mpi_op = op == 0 ? MPI_SUM : op == 1 ? MPI_MAX : MPI_MIN;
  if (op < 0 || op > 2) return MPI_ERR_OP;
  return MPI_Allreduce(MPI_IN_PLACE, x, n, MPI_DOUBLE, mpi_op, PETSC_COMM_WORLD);
}

int softbed_gather_doubles(const double *send, int count, double *recv, const int *counts,
                           const int *displs)
{
  return MPI_Gatherv(send, count, MPI_DOUBLE, recv, counts, displs, MPI_DOUBLE, 0,
                     PETSC_COMM_WORLD);
}

int softbed_alltoallv_doubles(const double *send, const int *send_counts, const int *send_displs,
                              double *recv, const int *recv_counts, const int *recv_displs)
{
  return MPI_Alltoallv(send, send_counts, send_displs, MPI_DOUBLE, recv, recv_counts, recv_displs,
                       MPI_DOUBLE, PETSC_COMM_WORLD);
}

int softbed_allgather_doubles(const double *send, int count, double *recv, const int *counts,
                              const int *displs)
{
  return MPI_Allgatherv(send, count, MPI_DOUBLE, recv, counts, displs, MPI_DOUBLE,
                        PETSC_COMM_WORLD);
}
