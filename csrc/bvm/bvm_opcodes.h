/*
 * bvm_opcodes.h -- the one table of Buzz VM instructions.
 *
 * Each instruction is one little-endian 32-bit word: bits 0..7 are the opcode
 * (the position of the row below, starting at 0), bits 8..31 the 24-bit
 * argument.  The Python compiler mirrors this table in
 * src/pybuzz/compiler/opcodes.py; a test checks that both agree.
 *
 * X(NAME, ARG, POP, PUSH)
 *   ARG   kind of argument:
 *           NONE  argument must be 0
 *           IMM   signed 24-bit immediate integer
 *           CONST index into the module's constant pool
 *           STR   index into the module's string table
 *           SLOT  local slot index (< nslots of the function)
 *           FUNC  index into the module's function table
 *           ADDR  absolute code word index inside the same function
 *           ARGC  number of call arguments
 *   POP   values popped (BVM_POP_ARGC1: ARG + 1)
 *   PUSH  values pushed
 *
 * Stack notation in the comments: [... a b] -> [... r], b is the top.
 */
#ifndef BVM_OPCODES_H
#define BVM_OPCODES_H

#define BVM_POP_ARGC1 (-1)

#define BVM_OPCODES(X)                                                        \
  X(NOP,     NONE,  0, 0) /* nothing                                    */ \
  X(DONE,    NONE,  0, 0) /* end of the top level: state DONE (main only)   */ \
  X(PUSHNIL, NONE,  0, 1) /* [...] -> [... nil]                             */ \
  X(PUSHI,   IMM,   0, 1) /* [...] -> [... int(arg)]                        */ \
  X(PUSHK,   CONST, 0, 1) /* [...] -> [... const[arg]] (int or float)       */ \
  X(PUSHS,   STR,   0, 1) /* [...] -> [... string[arg]]                     */ \
  X(POP,     NONE,  1, 0) /* [... a] -> [...]                               */ \
  X(DUP,     NONE,  1, 2) /* [... a] -> [... a a]                           */ \
  X(ADD,     NONE,  2, 1) /* [... a b] -> [... a+b]                         */ \
  X(SUB,     NONE,  2, 1) /* a-b                                            */ \
  X(MUL,     NONE,  2, 1) /* a*b                                            */ \
  X(DIV,     NONE,  2, 1) /* a/b                                            */ \
  X(MOD,     NONE,  2, 1) /* a%b                                            */ \
  X(POW,     NONE,  2, 1) /* a^b (always float)                             */ \
  X(UNM,     NONE,  1, 1) /* [... a] -> [... -a]                            */ \
  X(LAND,    NONE,  2, 1) /* a and b -> 1/0 (no short circuit)              */ \
  X(LOR,     NONE,  2, 1) /* a or b  -> 1/0                                 */ \
  X(LNOT,    NONE,  1, 1) /* not a   -> 1/0                                 */ \
  X(BAND,    NONE,  2, 1) /* a & b (integers)                               */ \
  X(BOR,     NONE,  2, 1) /* a | b                                          */ \
  X(BNOT,    NONE,  1, 1) /* !a (one's complement)                          */ \
  X(SHL,     NONE,  2, 1) /* a << (b & 31)                                  */ \
  X(SHR,     NONE,  2, 1) /* a >> (b & 31), arithmetic                      */ \
  X(EQ,      NONE,  2, 1) /* a == b -> 1/0 (three-way cmp, as upstream)     */ \
  X(NEQ,     NONE,  2, 1) /* a != b                                         */ \
  X(LT,      NONE,  2, 1) /* a <  b                                         */ \
  X(LTE,     NONE,  2, 1) /* a <= b                                         */ \
  X(GT,      NONE,  2, 1) /* a >  b                                         */ \
  X(GTE,     NONE,  2, 1) /* a >= b                                         */ \
  X(GLOAD,   STR,   0, 1) /* [...] -> [... globals[string[arg]]]            */ \
  X(GSTORE,  STR,   1, 0) /* [... v] -> [...]; globals[string[arg]] = v     */ \
  X(LLOAD,   SLOT,  0, 1) /* [...] -> [... slot[arg]] (absent: LNUM error)  */ \
  X(LSTORE,  SLOT,  1, 0) /* [... v] -> [...]; slot[arg] = v                */ \
  X(PUSHT,   NONE,  0, 1) /* [...] -> [... {}]                              */ \
  X(TPUT,    NONE,  3, 0) /* [... t k v] -> [...]; t[k] = v                 */ \
  X(TLIT,    NONE,  3, 1) /* [... t k v] -> [... t]; t[k] = v               */ \
  X(TGET,    NONE,  2, 1) /* [... t k] -> [... t[k]]                        */ \
  X(CLOSURE, FUNC,  0, 1) /* [...] -> [... closure of func[arg]]            */ \
  X(CALL,    ARGC,  BVM_POP_ARGC1, 1) /* [... f a1..an] -> [... result]     */ \
  X(RET0,    NONE,  0, 0) /* return nil                                     */ \
  X(RET1,    NONE,  1, 0) /* [... v] return v                               */ \
  X(JUMP,    ADDR,  0, 0) /* pc = arg                                       */ \
  X(JUMPZ,   ADDR,  1, 0) /* [... c] -> [...]; if c is nil or int 0: pc=arg */ \
  X(JUMPNZ,  ADDR,  1, 0) /* [... c] -> [...]; otherwise: pc = arg          */

typedef enum {
#define BVM_OP_ENUM(name, arg, pop, push) BVM_OP_##name,
  BVM_OPCODES(BVM_OP_ENUM)
#undef BVM_OP_ENUM
  BVM_OP__COUNT
} bvm_opcode;

#endif /* BVM_OPCODES_H */
