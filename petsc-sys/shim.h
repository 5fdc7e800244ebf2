/* What bindgen cannot express: macros that expand to expressions (communicators), and build facts. */
#ifndef SOFTBED_PETSC_SHIM_H
#define SOFTBED_PETSC_SHIM_H
#include <petscsys.h>

/* PETSC_COMM_WORLD and PETSC_COMM_SELF (the latter is the macro MPI_COMM_SELF). */
MPI_Comm softbed_comm_world(void);
MPI_Comm softbed_comm_self(void);

/* Version of the hypre library PETSc was configured with, or "none". */
const char *softbed_hypre_version(void);

/* The MPI library's own version string (MPI_Get_library_version), written into buf. */
int softbed_mpi_library_version(char *buf, int len);

/* PETSC_DECIDE / PETSC_DEFAULT / PETSC_DETERMINE are macros of enum-like integers. */
PetscInt softbed_petsc_decide(void);
PetscReal softbed_petsc_default_real(void);
/* External packages PETSc was configured with, space-separated (from petscconf.h). */
const char *softbed_external_packages(void);

/* Logical OR of flag over PETSC_COMM_WORLD (MPI_Allreduce; MPI_INT and MPI_LOR are macros). */
int softbed_any_rank(int flag, int *any);

/* Largest x over PETSC_COMM_WORLD (MPI_Allreduce, MPI_DOUBLE, MPI_MAX). */
int softbed_max_over_ranks(double x, double *max);

/* x[0..n] replaced by its sum (op 0), largest (1) or smallest (2) value over PETSC_COMM_WORLD,
   element by element (MPI_Allreduce in place; the operations are macros). */
int softbed_allreduce_doubles(double *x, int n, int op);

/* Every rank's count doubles from send, concatenated in rank order into recv on every rank
   (MPI_Allgatherv on PETSC_COMM_WORLD; counts and displs hold one entry per rank). */
int softbed_allgather_doubles(const double *send, int count, double *recv, const int *counts,
                              const int *displs);

/* Every rank's count doubles from send, concatenated in rank order into recv on rank 0 alone
   (MPI_Gatherv on PETSC_COMM_WORLD; counts and displs, one entry per rank, are read on rank 0). */
int softbed_gather_doubles(const double *send, int count, double *recv, const int *counts,
                           const int *displs);

/* MPI_Alltoallv of doubles on PETSC_COMM_WORLD (counts and displacements one entry per rank). */
int softbed_alltoallv_doubles(const double *send, const int *send_counts, const int *send_displs,
                              double *recv, const int *recv_counts, const int *recv_displs);

/* MPI_Abort on PETSC_COMM_WORLD. */
void softbed_abort(int code);

/* PetscFree is a macro. */
PetscErrorCode softbed_free(void *p);
#endif
