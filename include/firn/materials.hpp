// The constitutive models: one header each under materials/, listed in materials/registry.hpp.
// Pure functions of the deformation gradient (and, for viscosity, the velocity gradient) and a
// particle's model state: no particles, no grid, no MPI, no scene format.
#pragma once

#include "firn/materials/registry.hpp"
