/*
 * Libraries loaded on first use (LAPACKE, LCM, NLopt): linked into every
 * simulator, each made every process start resolve its symbols, though
 * most runs never call it.
 */
#include <dlfcn.h>
#include <pthread.h>

#include "nm_internal.h"

void *nm__dlopen_first(const char *const *names, size_t n, const char *what, const char *package,
                       char *err, size_t len)
{
    void *handle = NULL;
    for (size_t i = 0; i < n && handle == NULL; i++)
        handle = dlopen(names[i], RTLD_NOW | RTLD_LOCAL);
    if (handle == NULL)
        nm__format(err, len, "cannot load %s (%s): %s; install Debian's %s", what, names[0],
                   dlerror(), package);
    return handle;
}

const void *nm__loaded(pthread_once_t *once, void (*load)(void), const char *load_error,
                       const void *api, char *err, size_t len)
{
    pthread_once(once, load);
    if (load_error[0] != '\0') {
        nm__format(err, len, "%s", load_error);
        return NULL;
    }
    return api;
}
