#!/usr/bin/env bash
# Install the system packages midsole needs, only if something is missing.
# Idempotent: does nothing (and needs no network) when everything is present.
set -euo pipefail

# Debian packages: IPOPT 3.11.9 with MUMPS (and the tools to build ipopt-sys);
# chromium for the test that opens the report in a real browser (tests/report_browser.rs).
PKGS=(coinor-libipopt-dev libblas-dev liblapack-dev libopenblas0-serial cmake pkg-config libclang-dev gfortran chromium)

missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi

echo "setup: installing ${missing[*]}"
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
