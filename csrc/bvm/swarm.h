/*
 * swarm.h -- the swarm runtime of the Buzz VM: the
 * `neighbors`, `stigmergy` and `swarm` globals.  The message machinery and
 * the host entry points of the per-step life cycle are declared in bvm.h
 * (bvm_neighbors_reset ... bvm_msg_rejected); msg.h is the internal header
 * shared by swarm.c, neighbors.c, stigmergy.c, msg.c and swarm_core.c (the
 * one file that uses the core internals of bvm_int.h).
 *
 * The three openers are called by bvm_lib_open() (lib_open.c) in the
 * registration order of upstream's runtime names; each interns its names in
 * exactly the listed order:
 *   bvm_lib_open_neighbors: get filter kin nonkin foreach map reduce count
 *                           broadcast listen ignore neighbors
 *   bvm_lib_open_stigmergy: stigmergy create
 *   bvm_lib_open_swarm:     swarm create union intersection difference id
 */
#ifndef BVM_SWARM_H
#define BVM_SWARM_H

#include "bvm.h"

#ifdef __cplusplus
extern "C" {
#endif

int bvm_lib_open_neighbors(bvm_vm *vm);
int bvm_lib_open_stigmergy(bvm_vm *vm);
int bvm_lib_open_swarm(bvm_vm *vm);

#ifdef __cplusplus
}
#endif
#endif /* BVM_SWARM_H */
