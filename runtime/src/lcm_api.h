/*
 * LCM and the glib functions the LCM sink uses, through pointers filled by
 * dlopen when a run first streams or logs (lcm_api.c). Each pointer has the
 * type of the function LCM's and glib's own headers declare.
 */
#ifndef NM_LCM_API_H
#define NM_LCM_API_H

#include <stddef.h>

#include <glib.h>
#include <lcm/eventlog.h>
#include <lcm/lcm.h>

typedef struct nm_lcm_api {
    __typeof__(&lcm_create) create;
    __typeof__(&lcm_destroy) destroy;
    __typeof__(&lcm_publish) publish;
    __typeof__(&lcm_subscribe) subscribe;
    __typeof__(&lcm_unsubscribe) unsubscribe;
    __typeof__(&lcm_handle_timeout) handle_timeout;
    __typeof__(&lcm_subscription_set_queue_capacity) set_queue_capacity;
    __typeof__(&lcm_eventlog_create) eventlog_create;
    __typeof__(&lcm_eventlog_destroy) eventlog_destroy;
    __typeof__(&lcm_eventlog_write_event) eventlog_write_event;
    __typeof__(&g_regex_escape_string) regex_escape_string;
    __typeof__(&g_free) free;
    __typeof__(&g_random_int) random_int;
} nm_lcm_api;

/* The loaded API (the same for the whole process), or NULL with err saying
 * why (LCM not installed). Thread-safe. */
const nm_lcm_api *nm__lcm_open(char *err, size_t len);

#endif
