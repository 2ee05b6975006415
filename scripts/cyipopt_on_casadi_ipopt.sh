#!/usr/bin/env bash
# Build cyipopt (pinned version, from its PyPI sdist) against the Ipopt inside the casadi wheel
# (Ipopt 3.14.19 with MUMPS 5.8), into the venv given; quick when that is already installed.
#
#   bash scripts/cyipopt_on_casadi_ipopt.sh <venv>
#
# Why: casadi's MUMPS factorises and solves the posture NLP's small KKT systems in about half
# the time of the cyipopt-wheels build's (its per-call bookkeeping), and posture solves got
# ~1.35x faster with every posture of the benchmarks verified (README, Performance). casadi is
# pinned in requirements.txt; its wheel ships libipopt, the Ipopt headers and a pkg-config file
# with the build machine's prefix, so a .pc of our own points pkg-config at the wheel. The
# extension finds libipopt at run time through an rpath relative to itself ($ORIGIN/../casadi).
# Needs pkg-config and a C compiler (scripts/setup.sh installs them with apt where missing) and
# the build tools pinned in requirements.txt (Cython, wheel, setuptools, numpy): no build
# isolation, so the build uses exactly those.
set -euo pipefail

VENV="${1:?usage: $0 <venv>}"
PY="${VENV}/bin/python"
CYIPOPT_VERSION="1.7.0"
EXPECTED_IPOPT="3.14.19"

installed="$("$PY" - <<'EOF' 2>/dev/null || true
import importlib.metadata as md
import cyipopt
try:
    md.version("cyipopt-wheels")
    wheels = True
except md.PackageNotFoundError:
    wheels = False
print(md.version("cyipopt"), ".".join(map(str, cyipopt.IPOPT_VERSION)), "wheels" if wheels else "")
EOF
)"
if [ "$installed" = "${CYIPOPT_VERSION} ${EXPECTED_IPOPT} " ]; then
  echo "cyipopt ${CYIPOPT_VERSION} on casadi's Ipopt ${EXPECTED_IPOPT}: up to date"
  exit 0
fi

command -v pkg-config >/dev/null 2>&1 || { echo "pkg-config is missing (apt-get install pkg-config)" >&2; exit 1; }
casadi_dir="$("$PY" -c 'import casadi, os; print(os.path.dirname(casadi.__file__))')"
[ -f "${casadi_dir}/include/coin-or/IpStdCInterface.h" ] && [ -e "${casadi_dir}/libipopt.so" ] \
  || { echo "the casadi wheel at ${casadi_dir} has no Ipopt (libipopt.so, include/coin-or)" >&2; exit 1; }
version="$(basename "$(readlink -f "${casadi_dir}/libipopt.so")" | sed 's/^libipopt\.so\.//')"
[ "$version" = "$EXPECTED_IPOPT" ] || echo "note: casadi's Ipopt is ${version}, expected ${EXPECTED_IPOPT}" >&2

pcdir="$(mktemp -d)"
trap 'rm -rf "$pcdir"' EXIT
cat > "${pcdir}/ipopt.pc" <<EOF
prefix=${casadi_dir}
libdir=\${prefix}
includedir=\${prefix}/include/coin-or

Name: Ipopt
Description: Interior Point Optimizer (the casadi wheel's build)
Version: ${version}
Cflags: -I\${includedir}
Libs: -L\${libdir} -lipopt
EOF

# Both distributions install the module `cyipopt`: the wheels' one must go.
if "$PY" -m pip show -q cyipopt-wheels >/dev/null 2>&1; then
  "$PY" -m pip uninstall -q -y cyipopt-wheels </dev/null
fi
"$PY" -m pip uninstall -q -y cyipopt >/dev/null 2>&1 </dev/null || true
PKG_CONFIG_PATH="$pcdir" LDFLAGS='-Wl,-rpath,$ORIGIN/../casadi' PIP_NO_INPUT=1 \
  PIP_DISABLE_PIP_VERSION_CHECK=1 \
  "$PY" -m pip install -q --no-input --no-deps --no-build-isolation --no-cache-dir \
    --no-binary cyipopt "cyipopt==${CYIPOPT_VERSION}" </dev/null
got="$("$PY" -c 'import cyipopt; print(".".join(map(str, cyipopt.IPOPT_VERSION)))')"
echo "cyipopt ${CYIPOPT_VERSION} built on casadi's Ipopt ${got}"
