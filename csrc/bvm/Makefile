# Makefile -- libbvm.a (every csrc/bvm/*.c), the bvmrun runner and the
# module fuzz driver.
#   make            libbvm.a + ../tools/bvmrun
#   make SANITIZE=1 the same with ASan/UBSan (separate build directory)
#   make fuzz       ../tools/fuzz_module (libFuzzer with clang, else a plain driver)
#   make test       run the C regression tests (csrc/tools/tests)
#   make stress     the tests with ASan/UBSan and a collection at every safe point
CC ?= cc
CFLAGS_BASE = -std=c11 -O2 -Wall -Wextra -Wpedantic -Werror
ifeq ($(SANITIZE),1)
CFLAGS_BASE += -fsanitize=address,undefined -fno-omit-frame-pointer -g
LDFLAGS_SAN = -fsanitize=address,undefined
BUILD = build-san
SUFFIX = -san
else
BUILD = build
SUFFIX =
endif
CFLAGS ?=
ALL_CFLAGS = $(CFLAGS_BASE) $(CFLAGS)
TOOLS = ../tools

SRCS = $(wildcard *.c)
OBJS = $(patsubst %.c,$(BUILD)/%.o,$(SRCS))
HDRS = $(wildcard *.h)
LIB = $(BUILD)/libbvm.a

.PHONY: all clean fuzz test stress
all: $(LIB) $(if $(SUFFIX),,libbvm.a) $(TOOLS)/bvmrun$(SUFFIX)

$(BUILD):
	mkdir -p $(BUILD)

$(BUILD)/%.o: %.c $(HDRS) | $(BUILD)
	$(CC) $(ALL_CFLAGS) -c $< -o $@

$(LIB): $(OBJS)
	rm -f $@
	ar rcs $@ $(OBJS)

libbvm.a: $(LIB)
	cp $(LIB) libbvm.a

# Tools link the whole archive (every module of the VM, as the extension has).
$(TOOLS)/bvmrun$(SUFFIX): $(TOOLS)/bvmrun.c $(LIB)
	$(CC) $(ALL_CFLAGS) -I. $< -Wl,--whole-archive $(LIB) -Wl,--no-whole-archive $(LDFLAGS_SAN) -lm -o $@

HAVE_CLANG := $(shell command -v clang 2>/dev/null)
fuzz: $(LIB)
ifneq ($(HAVE_CLANG),)
	clang -std=c11 -O1 -g -fsanitize=fuzzer,address,undefined -DBVM_LIBFUZZER -I. $(TOOLS)/fuzz_module.c $(SRCS) -lm -o $(TOOLS)/fuzz_module
else
	$(CC) $(ALL_CFLAGS) -I. $(TOOLS)/fuzz_module.c -Wl,--whole-archive $(LIB) -Wl,--no-whole-archive $(LDFLAGS_SAN) -lm -o $(TOOLS)/fuzz_module
endif

test: all
	BVMLIB=$(LIB) TEST_CFLAGS="$(LDFLAGS_SAN)" sh $(TOOLS)/tests/run.sh $(abspath $(TOOLS)/bvmrun$(SUFFIX))

# GC stress: ASan/UBSan build that collects at every safe point
stress:
	GC_STRESS=1 $(MAKE) SANITIZE=1 CFLAGS=-DBVM_GC_STRESS BUILD=build-stress SUFFIX=-stress test

clean:
	rm -rf build build-san build-stress libbvm.a $(TOOLS)/bvmrun $(TOOLS)/bvmrun-san $(TOOLS)/bvmrun-stress $(TOOLS)/fuzz_module
