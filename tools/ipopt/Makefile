# Experiments on IPOPT's own algorithm (issue 15; README, "Where the solver time goes").
# keep_shift.so links nothing but libdl; it needs Debian's libipopt at run time.
CXXFLAGS ?= -O2 -Wall -Wextra

all: keep_shift.so

keep_shift.so: keep_shift.cc
	$(CXX) $(CXXFLAGS) -shared -fPIC -o $@ $< -ldl

clean:
	rm -f keep_shift.so

.PHONY: all clean
