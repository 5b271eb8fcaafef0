# Makefile -- swarm runtime tests (run from this directory, after building
# the VM library with `make -C ../../bvm` and, for fuzz, `make -C ../../bvm SANITIZE=1`).
#   make test   build ../swarmsim and ../test_api, run run.py (multi-robot
#               traces, errors.txt, host API checks)
#   make fuzz   build ../fuzz_msg against the sanitizer library and run it
CC ?= cc
BVM = ../../bvm
CFLAGS = -std=c11 -O2 -Wall -Wextra -Wpedantic -Werror
SANFLAGS = -std=c11 -O1 -g -Wall -Wextra -Wpedantic -Werror -fsanitize=address,undefined -fno-omit-frame-pointer
PY ?= python3
ITER ?= 20000

.PHONY: all test fuzz clean
all: ../swarmsim ../test_api

../swarmsim: ../swarmsim.c $(BVM)/libbvm.a $(BVM)/bvm.h
	$(CC) $(CFLAGS) -I$(BVM) ../swarmsim.c $(BVM)/libbvm.a -lm -o $@

../test_api: test_api.c $(BVM)/libbvm.a $(BVM)/bvm.h
	$(CC) $(CFLAGS) -I$(BVM) test_api.c $(BVM)/libbvm.a -lm -o $@

../fuzz_msg: ../fuzz_msg.c $(BVM)/build-san/libbvm.a $(BVM)/bvm.h
	$(CC) $(SANFLAGS) -I$(BVM) ../fuzz_msg.c $(BVM)/build-san/libbvm.a -lm -o $@

test: ../swarmsim ../test_api
	$(PY) run.py --swarmsim ../swarmsim

fuzz: ../fuzz_msg
	$(PY) -c "import sys; sys.path.insert(0, '../../../src'); from pybuzz.compiler import compile_source; open('/tmp/swarm_fuzz.bo', 'wb').write(compile_source(open('fuzz/fuzz.bzz').read()))"
	../fuzz_msg /tmp/swarm_fuzz.bo $(ITER) 1
	../fuzz_msg /tmp/swarm_fuzz.bo $(ITER) 2
	../fuzz_msg /tmp/swarm_fuzz.bo $(ITER) 3 2000 2>/dev/null

clean:
	rm -f ../swarmsim ../fuzz_msg ../test_api
