/*
 * liblcm, loaded when a run first streams over LCM or writes an LCM log.
 * Linked into every simulator it made each process start resolve LCM's,
 * glib's and PCRE's symbols: ~300k instructions, a third of an empty run
 * (callgrind). The message types' encoders and decoders (lcm-gen's C,
 * without its publish and subscribe helpers) need no library. Once loaded
 * it stays for the process.
 */
#include <dlfcn.h>
#include <pthread.h>

#include "lcm_api.h"
#include "nm_internal.h"

static nm_lcm_api api;
static char load_error[256];
static pthread_once_t load_once = PTHREAD_ONCE_INIT;

/* POSIX: object and function pointers convert through dlsym. The glib
 * functions are found in liblcm's dependencies. */
#define NM_LCM_SYM(field, name) (*(void **)&api.field = dlsym(handle, name)) != NULL

static void load(void)
{
    static const char *const names[] = {"liblcm.so.1", "liblcm.so"};
    void *handle = nm__dlopen_first(names, sizeof names / sizeof names[0], "LCM", "liblcm1",
                                    load_error, sizeof load_error);
    if (handle == NULL)
        return;
    int ok = NM_LCM_SYM(create, "lcm_create") && NM_LCM_SYM(destroy, "lcm_destroy")
             && NM_LCM_SYM(publish, "lcm_publish") && NM_LCM_SYM(subscribe, "lcm_subscribe")
             && NM_LCM_SYM(unsubscribe, "lcm_unsubscribe")
             && NM_LCM_SYM(handle_timeout, "lcm_handle_timeout")
             && NM_LCM_SYM(set_queue_capacity, "lcm_subscription_set_queue_capacity")
             && NM_LCM_SYM(eventlog_create, "lcm_eventlog_create")
             && NM_LCM_SYM(eventlog_destroy, "lcm_eventlog_destroy")
             && NM_LCM_SYM(eventlog_write_event, "lcm_eventlog_write_event")
             && NM_LCM_SYM(regex_escape_string, "g_regex_escape_string")
             && NM_LCM_SYM(free, "g_free") && NM_LCM_SYM(random_int, "g_random_int");
    if (!ok)
        nm__format(load_error, sizeof load_error,
                   "cannot load LCM (liblcm.so.1): a function is missing: %s", dlerror());
}

const nm_lcm_api *nm__lcm_open(char *err, size_t len)
{
    return nm__loaded(&load_once, load, load_error, &api, err, len);
}
