# Diagnostics of IPOPT's MUMPS calls (issue 15; README, "Where the solver time goes").
# Needs Debian's libmumps-seq-dev (installed by scripts/setup.sh).
CFLAGS ?= -O2 -Wall -Wextra

all: mumps_trace.so kkt_bench

mumps_trace.so: trace.c
	$(CC) $(CFLAGS) -shared -fPIC -o $@ $< -ldl

kkt_bench: kkt_bench.c
	$(CC) $(CFLAGS) -o $@ $< -ldmumps_seq

clean:
	rm -f mumps_trace.so kkt_bench

.PHONY: all clean
