/*
 * NLopt through pointers filled by dlopen when an optimisation first runs
 * (nlopt_api.c). Each pointer has the type NLopt's own header declares.
 */
#ifndef NM_NLOPT_API_H
#define NM_NLOPT_API_H

#include <stddef.h>

#include <nlopt.h>

typedef struct nm_nlopt_api {
    __typeof__(&nlopt_create) create;
    __typeof__(&nlopt_destroy) destroy;
    __typeof__(&nlopt_set_lower_bounds) set_lower_bounds;
    __typeof__(&nlopt_set_upper_bounds) set_upper_bounds;
    __typeof__(&nlopt_set_min_objective) set_min_objective;
    __typeof__(&nlopt_set_maxeval) set_maxeval;
    __typeof__(&nlopt_set_xtol_rel) set_xtol_rel;
    __typeof__(&nlopt_set_maxtime) set_maxtime;
    __typeof__(&nlopt_add_inequality_constraint) add_inequality_constraint;
    __typeof__(&nlopt_optimize) optimize;
    __typeof__(&nlopt_srand) srand;
    __typeof__(&nlopt_algorithm_name) algorithm_name;
    __typeof__(&nlopt_algorithm_from_string) algorithm_from_string;
    __typeof__(&nlopt_result_to_string) result_to_string;
} nm_nlopt_api;

/* The loaded API (the same for the whole process), or NULL with err saying
 * why (NLopt not installed). Thread-safe. */
const nm_nlopt_api *nm__nlopt_open(char *err, size_t len);

#endif
