#!/usr/bin/env bash
# Build Debian's sequential MUMPS again from Debian's own source package, with the
# same patches and configuration but compiled for x86-64-v3 (AVX2, FMA) with -O3 and
# floating-point contraction off, into $MIDSOLE_MUMPS_ROOT (default
# /var/cache/midsole/mumps-x86-64-v3). midsole's processes load it in place of the
# installed libdmumps_seq when it is there (ocp::numenv::tuned_mumps_dir).
#
# Why (issue 15, README "Where the solver time goes", session 15): Debian compiles
# MUMPS for generic x86-64 (SSE2), and MUMPS's own loops (the rank-one updates inside
# a pivot block, assembly, copies) are a third of an exact-Hessian iteration. With
# contraction off and without -ffast-math the compiler vectorises only element-wise
# operations and keeps every sum in source order, so the factors are bit-identical to
# the installed library's (tests/hardening.rs checks a worker solve with both).
#
# Not fatal: if anything is missing (no source package, no AVX2, a failed build) this
# says why and leaves no library behind; the installed MUMPS then gives the same bits.
# Idempotent: does nothing when the library for the installed version is there.
set -uo pipefail

ROOT="${MIDSOLE_MUMPS_ROOT:-/var/cache/midsole/mumps-x86-64-v3}"
say() { echo "build-mumps: $*" >&2; }

# The instruction sets of x86-64-v3 (the same list as ocp::numenv::cpu_runs_x86_64_v3;
# /proc/cpuinfo calls lzcnt "abm").
for f in avx2 fma bmi1 bmi2 abm movbe f16c; do
  grep -qw "$f" /proc/cpuinfo || { say "this CPU lacks $f (not x86-64-v3); the installed MUMPS is used"; exit 0; }
done
# The source package of the installed library, so that only the compiler flags differ.
VERSION="$(dpkg-query -W -f='${source:Version}' libmumps-seq-5.5 2>/dev/null)" \
  || { say "libmumps-seq-5.5 is not installed"; exit 0; }
# midsole's own patches (scripts/mumps-patches, each saying why and that it keeps every
# bit) are part of what the stamp records, so a changed set rebuilds the library.
PATCHES="$(cd "$(dirname "$0")" && pwd)/mumps-patches"
PATCH_SUM="$(cat "$PATCHES"/*.patch 2>/dev/null | sha256sum | cut -c1-16)"
STAMP="$ROOT/lib/.version"
if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$VERSION patches $PATCH_SUM" ] && [ -e "$ROOT/lib/libdmumps_seq-5.5.so" ]; then
  exit 0
fi

work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
chmod 755 "$work"
# A private apt state with Debian's source index: the system's apt configuration
# stays as it is.
mkdir -p "$work/apt/parts" "$work/apt/lists/partial"
codename="$(. /etc/os-release && echo "${VERSION_CODENAME:-bookworm}")"
cat > "$work/apt/parts/debian-src.sources" <<EOF
Types: deb-src
URIs: http://deb.debian.org/debian
Suites: $codename
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
EOF
apt_src=(-o Dir::Etc::SourceParts="$work/apt/parts" -o Dir::Etc::SourceList="$work/apt/none.list"
  -o Dir::State::Lists="$work/apt/lists" -o APT::Sandbox::User=root)
if ! apt-get -qq "${apt_src[@]}" update >/dev/null 2>&1 \
  || ! (cd "$work" && apt-get -qq "${apt_src[@]}" source --download-only "mumps=$VERSION" >/dev/null 2>&1); then
  say "could not fetch Debian's source of mumps $VERSION; the installed MUMPS is used"
  exit 0
fi
orig="$(ls "$work"/mumps_*.orig.tar.gz 2>/dev/null | head -n1)"
deb="$(ls "$work"/mumps_*.debian.tar.* 2>/dev/null | head -n1)"
[ -n "$orig" ] && [ -n "$deb" ] || { say "source package incomplete"; exit 0; }
mkdir "$work/src" && tar -xzf "$orig" -C "$work/src" --strip-components=1 && tar -xf "$deb" -C "$work/src" \
  || { say "could not unpack the source"; exit 0; }
cd "$work/src" || exit 0
while read -r p; do
  case "$p" in ''|'#'*) continue ;; esac
  patch -p1 -s < "debian/patches/$p" || { say "patch $p failed"; exit 0; }
done < debian/patches/series
for p in "$PATCHES"/*.patch; do
  [ -e "$p" ] || continue
  patch -p1 -s < "$p" || { say "midsole's patch $(basename "$p") failed"; exit 0; }
done
# Debian's sequential configuration with other optimisation flags.
flags='-O3 -march=x86-64-v3 -ffp-contract=off'
sed -e "s/^OPTF    := .*/OPTF    := $flags \$(OPTF_64BIT) \$(OPTF_DEBIAN) -Dintel_/" \
    -e "s/^OPTC    := .*/OPTC    := $flags \$(OPTC_64BIT)/" debian/Makefile.seq.inc > Makefile.inc
grep -q -- "-march=x86-64-v3" Makefile.inc || { say "Debian's Makefile.seq.inc has changed"; exit 0; }
say "building MUMPS $VERSION for x86-64-v3 (about a minute on 2 cores)"
if ! make -j"$(nproc)" PLAT=_seq OPTF_DEBIAN=-fallow-argument-mismatch dshared > "$work/build.log" 2>&1; then
  tail -n 20 "$work/build.log" >&2
  say "build failed; the installed MUMPS is used"
  exit 0
fi
mkdir -p "$ROOT" && rm -rf "$ROOT/lib.new" && mkdir "$ROOT/lib.new" \
  && cp -a lib/*.so* "$ROOT/lib.new/" && echo "$VERSION patches $PATCH_SUM" > "$ROOT/lib.new/.version" \
  && rm -rf "$ROOT/lib" && mv "$ROOT/lib.new" "$ROOT/lib" \
  || { say "could not install into $ROOT"; exit 0; }
say "installed into $ROOT/lib"
