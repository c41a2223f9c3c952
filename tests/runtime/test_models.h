/*
 * Hand-written nm_model descriptors, shaped as `nmc compile` generates them,
 * for the runtime's tests. Each is the smallest model that exercises one
 * part of the runtime; see test_models.c for the equations.
 */
#ifndef NM_TEST_MODELS_H
#define NM_TEST_MODELS_H

#include "nm/nm.h"

/* x' = -k x, x(0) = 1, k = 2 1/s; no outputs declared (all states recorded). */
extern const nm_model nm_test_decay;
/* x' = u, u = step(0.5 s, 1); with a second state z' = pulse(0.2 s, 0.1 s, 3). */
extern const nm_model nm_test_step;
/* x' = x^2, x(0) = 1 (blows up at t = 1); y' = -y, y(0) = 1. */
extern const nm_model nm_test_blowup;
/* A linear pendulum with params, bounds, units, experiments and a variant. */
extern const nm_model nm_test_pendulum;
/* No states: y = ramp(0.2, 0.6, 0, 1) as an output only. */
extern const nm_model nm_test_stateless;

/* The unit table the compiler writes into every model. */
extern const nm_unit_symbol nm_test_units[];
extern const int nm_test_n_units;
extern const nm_unit_prefix nm_test_prefixes[];
extern const int nm_test_n_prefixes;

#endif
