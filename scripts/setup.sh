#!/usr/bin/env bash
# Install the system packages and the Python environment midsole needs, only if
# something is missing.
# Idempotent: does nothing (and needs no network) when everything is present.
set -euo pipefail

# Debian packages: IPOPT 3.11.9 with MUMPS (and the tools to build ipopt-sys);
# chromium for the test that opens the report in a real browser (tests/report_browser.rs).
# libscotch-dev (SCOTCH's Fortran header), patch and xz-utils: to build MUMPS for this CPU
# from Debian's source package (scripts/build-mumps.sh).
PKGS=(coinor-libipopt-dev libmumps-seq-dev libblas-dev liblapack-dev libopenblas0-serial cmake pkg-config libclang-dev gfortran libscotch-dev patch xz-utils chromium)

# Debian's threaded OpenBLAS, unpacked (not installed: installing it would make it the
# system's BLAS through the alternatives) for tests/hardening.rs, which checks that a
# worker gives the serial bits whatever BLAS the system selects.
THREADED_BLAS_DIR="${MIDSOLE_THREADED_BLAS_ROOT:-/var/cache/midsole/openblas-pthread}"
if [ ! -e "$THREADED_BLAS_DIR/usr/lib/x86_64-linux-gnu/openblas-pthread/libblas.so.3" ] && [ "$(uname -m)" = x86_64 ]; then
  echo "setup: unpacking libopenblas0-pthread into $THREADED_BLAS_DIR"
  tmp="$(mktemp -d)"
  chmod 777 "$tmp" # apt's download user (_apt) writes there
  if [ -z "$(ls /var/lib/apt/lists/ 2>/dev/null | grep -v -e lock -e partial)" ]; then
    $( [ "$(id -u)" -ne 0 ] && echo sudo ) apt-get update -qq
  fi
  # Only one test needs it: a failure here is reported by that test, not fatal to setup.
  if (cd "$tmp" && apt-get download -qq libopenblas0-pthread) && mkdir -p "$THREADED_BLAS_DIR" \
    && dpkg-deb -x "$tmp"/libopenblas0-pthread_*.deb "$THREADED_BLAS_DIR"; then :; else
    echo "setup: could not unpack libopenblas0-pthread (tests/hardening.rs will say so)" >&2
  fi
  rm -rf "$tmp"
fi

missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

# Debian's MUMPS compiled for x86-64-v3 (same source and patches, bit-identical
# factors, about 9 % faster factorizations), loaded by midsole in place of the
# installed one; not fatal when it cannot be built (the installed one gives the same bits).
bash "$(dirname "$0")/build-mumps.sh"

# Python virtual environment with OpenSim (PyPI wheel), used by tests/opensim_export.rs
# to check the OpenSim export with OpenSim itself. Lives in .venv (git-ignored; override
# with MIDSOLE_VENV); nothing is fetched when opensim already imports there.
VENV="${MIDSOLE_VENV:-$(cd "$(dirname "$0")/.." && pwd)/.venv}"
OPENSIM_VERSION=4.6
if ! "$VENV/bin/python" -c "import opensim, sys; sys.exit(0 if opensim.__version__.startswith('$OPENSIM_VERSION') else 1)" 2>/dev/null; then
  echo "setup: creating $VENV with opensim $OPENSIM_VERSION"
  # A Debian Python without ensurepip needs python3-venv first.
  if ! python3 -m venv "$VENV"; then
    $SUDO apt-get update -qq
    $SUDO apt-get install -y -qq --no-install-recommends python3-venv
    python3 -m venv "$VENV"
  fi
  "$VENV/bin/python" -m pip install -q --disable-pip-version-check "opensim==$OPENSIM_VERSION"
  "$VENV/bin/python" -c "import opensim; print('setup: opensim', opensim.__version__)"
fi
