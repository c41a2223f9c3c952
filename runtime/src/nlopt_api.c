/*
 * libnlopt, loaded when an optimisation first runs: linked into every
 * simulator it cost each process start ~170k instructions of symbol
 * resolution (callgrind, a program linking only it against one that does
 * not), most runs never optimise. Once loaded it stays for the process.
 */
#include <dlfcn.h>
#include <pthread.h>

#include "nlopt_api.h"
#include "nm_internal.h"

static nm_nlopt_api api;
static char load_error[256];
static pthread_once_t load_once = PTHREAD_ONCE_INIT;

/* POSIX: object and function pointers convert through dlsym. */
#define NM_NLOPT_SYM(field) (*(void **)&api.field = dlsym(handle, "nlopt_" #field)) != NULL

static void load(void)
{
    static const char *const names[] = {"libnlopt.so.0", "libnlopt.so"};
    void *handle = nm__dlopen_first(names, sizeof names / sizeof names[0], "NLopt", "libnlopt0",
                                    load_error, sizeof load_error);
    if (handle == NULL)
        return;
    int ok = NM_NLOPT_SYM(create) && NM_NLOPT_SYM(destroy) && NM_NLOPT_SYM(set_lower_bounds)
             && NM_NLOPT_SYM(set_upper_bounds) && NM_NLOPT_SYM(set_min_objective)
             && NM_NLOPT_SYM(set_maxeval) && NM_NLOPT_SYM(set_xtol_rel) && NM_NLOPT_SYM(set_maxtime)
             && NM_NLOPT_SYM(add_inequality_constraint) && NM_NLOPT_SYM(optimize)
             && NM_NLOPT_SYM(srand) && NM_NLOPT_SYM(algorithm_name)
             && NM_NLOPT_SYM(algorithm_from_string) && NM_NLOPT_SYM(result_to_string);
    if (!ok)
        nm__format(load_error, sizeof load_error,
                   "cannot load NLopt (libnlopt.so.0): a function is missing: %s", dlerror());
}

const nm_nlopt_api *nm__nlopt_open(char *err, size_t len)
{
    return nm__loaded(&load_once, load, load_error, &api, err, len);
}
