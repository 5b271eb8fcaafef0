/*
 * hub_api.h -- the C API of the Buzz VM as used by pybuzz.hub._hubloop.
 *
 * _hubloop does not link its own copy of the VM: the VMs it drives were
 * created by pybuzz._bvm, and a second copy of the runtime would register
 * its natives under other function pointers (duplicate native-list entries,
 * B37).  Instead every bvm_* function used here is called through a table of
 * pointers filled once, at import, with the addresses exported by the
 * already loaded pybuzz._bvm extension (see _hubloop.pyx, _bind_api).
 *
 * This header must come after bvm.h: it turns the names into calls through
 * the table.  The table is written only at import time (single assignment).
 */
#ifndef PYBUZZ_HUB_API_H
#define PYBUZZ_HUB_API_H

#include "bvm.h"

#define HUB_API_FUNCS(X)                                                                  \
  X(int, bvm_neighbors_reset, (bvm_vm *))                                                 \
  X(int, bvm_neighbor_add, (bvm_vm *, uint16_t, float, float, float))                     \
  X(int, bvm_neighbors_set,                                                                \
    (bvm_vm *, uint32_t, const uint16_t *, const float *, const float *, const float *))  \
  X(int, bvm_in_push, (bvm_vm *, uint16_t, const uint8_t *, size_t))                      \
  X(int, bvm_process_in, (bvm_vm *))                                                      \
  X(int, bvm_process_out, (bvm_vm *))                                                     \
  X(size_t, bvm_out_peek, (bvm_vm *, const uint8_t **))                                   \
  X(void, bvm_out_pop, (bvm_vm *))                                                        \
  X(uint32_t, bvm_out_count, (const bvm_vm *))                                            \
  X(uint64_t, bvm_msg_rejected, (const bvm_vm *))                                         \
  X(int, bvm_call, (bvm_vm *, bvm_value, int, const bvm_value *, bvm_value *))             \
  X(bvm_state, bvm_get_state, (const bvm_vm *))                                           \
  X(bvm_module *, bvm_module_of, (const bvm_vm *))                                        \
  X(bvm_value, bvm_table_new, (bvm_vm *))                                                 \
  X(bvm_value, bvm_table_new_sized, (bvm_vm *, uint32_t))                                 \
  X(int, bvm_table_put, (bvm_vm *, bvm_value, bvm_value, bvm_value))                      \
  X(int, bvm_table_get, (bvm_vm *, bvm_value, bvm_value, bvm_value *))                    \
  X(int, bvm_table_get_hint, (bvm_vm *, bvm_value, bvm_value, uint32_t *, bvm_value *))    \
  X(uint32_t, bvm_table_size, (bvm_value))                                                \
  X(uint32_t, bvm_table_entries, (bvm_value, bvm_value *, bvm_value *, uint32_t))         \
  X(bvm_value, bvm_float, (float))                                                        \
  X(bvm_value, bvm_int, (int32_t))                                                        \
  X(bvm_value, bvm_nil, (void))                                                           \
  X(bvm_type, bvm_typeof, (bvm_value))                                                    \
  X(const char *, bvm_type_name, (bvm_type))                                              \
  X(int32_t, bvm_int_of, (bvm_value))                                                     \
  X(float, bvm_float_of, (bvm_value))                                                     \
  X(const char *, bvm_string_data, (bvm_value, size_t *))                                 \
  X(int, bvm_register, (bvm_vm *, const char *, bvm_native_fn, void *))                   \
  X(int, bvm_raise, (bvm_vm *, bvm_error, const char *, ...))                             \
  X(size_t, bvm_memory_used, (const bvm_vm *))                                            \
  X(bvm_value, bvm_string, (bvm_vm *, const char *, size_t))                              \
  X(int32_t, bvm_ref, (bvm_vm *, bvm_value))                                              \
  X(bvm_value, bvm_globals_table, (bvm_vm *))                                             \
  X(void, bvm_gc, (bvm_vm *))                                                             \
  X(void, bvm_prefetch, (const bvm_vm *))                                                 \
  X(void, bvm_prefetch_part, (const bvm_vm *, unsigned, unsigned))

typedef struct {
#define HUB_API_FIELD(ret, name, args) ret(*name) args;
  HUB_API_FUNCS(HUB_API_FIELD)
#undef HUB_API_FIELD
} hub_api_t;

static hub_api_t hub_api;

/* Names of the functions, in table order (for the binder). */
static const char *const hub_api_names[] = {
#define HUB_API_NAME(ret, name, args) #name,
    HUB_API_FUNCS(HUB_API_NAME)
#undef HUB_API_NAME
};
#define HUB_API_COUNT (sizeof(hub_api_names) / sizeof(hub_api_names[0]))

/* Store address i of the table (called once per function at import). */
static void hub_api_set(size_t i, void *addr) { ((void **)&hub_api)[i] = addr; }
static int hub_api_complete(void) {
  size_t i;
  for (i = 0; i < HUB_API_COUNT; i++)
    if (((void **)&hub_api)[i] == NULL) return 0;
  return 1;
}

#define bvm_neighbors_reset (hub_api.bvm_neighbors_reset)
#define bvm_neighbor_add (hub_api.bvm_neighbor_add)
#define bvm_neighbors_set (hub_api.bvm_neighbors_set)
#define bvm_in_push (hub_api.bvm_in_push)
#define bvm_process_in (hub_api.bvm_process_in)
#define bvm_process_out (hub_api.bvm_process_out)
#define bvm_out_peek (hub_api.bvm_out_peek)
#define bvm_out_pop (hub_api.bvm_out_pop)
#define bvm_out_count (hub_api.bvm_out_count)
#define bvm_msg_rejected (hub_api.bvm_msg_rejected)
#define bvm_call (hub_api.bvm_call)
#define bvm_get_state (hub_api.bvm_get_state)
#define bvm_module_of (hub_api.bvm_module_of)
#define bvm_table_new (hub_api.bvm_table_new)
#define bvm_table_new_sized (hub_api.bvm_table_new_sized)
#define bvm_table_put (hub_api.bvm_table_put)
#define bvm_table_get (hub_api.bvm_table_get)
#define bvm_table_get_hint (hub_api.bvm_table_get_hint)
#define bvm_table_size (hub_api.bvm_table_size)
#define bvm_table_entries (hub_api.bvm_table_entries)
#define bvm_float (hub_api.bvm_float)
#define bvm_int (hub_api.bvm_int)
#define bvm_nil (hub_api.bvm_nil)
#define bvm_typeof (hub_api.bvm_typeof)
#define bvm_type_name (hub_api.bvm_type_name)
#define bvm_int_of (hub_api.bvm_int_of)
#define bvm_float_of (hub_api.bvm_float_of)
#define bvm_string_data (hub_api.bvm_string_data)
#define bvm_register (hub_api.bvm_register)
#define bvm_raise (hub_api.bvm_raise)
#define bvm_memory_used (hub_api.bvm_memory_used)
#define bvm_string (hub_api.bvm_string)
#define bvm_ref (hub_api.bvm_ref)
#define bvm_globals_table (hub_api.bvm_globals_table)
#define bvm_gc (hub_api.bvm_gc)
#define bvm_prefetch (hub_api.bvm_prefetch)
#define bvm_prefetch_part (hub_api.bvm_prefetch_part)

#endif /* PYBUZZ_HUB_API_H */
