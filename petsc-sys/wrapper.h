/* Everything softbed calls in PETSc: the KSP header pulls in PC, Mat, Vec, IS and the options database. */
#include <petscksp.h>
#include "shim.h"
