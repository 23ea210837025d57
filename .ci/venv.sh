# shellcheck shell=bash
# Sourced by run_tests.sh and run_demo.sh from the repository root: creates .venv (or reuses it)
# with python3.12 or python3.11, installs the package into it in editable mode with all extras,
# and puts .venv/bin first on PATH. The install is skipped while setup.py and package.xml are
# unchanged (stamp file .venv/.installed-<hash>). After an install it runs tsp_mds_warmup, which
# compiles the numba kernels into their on-disk cache (see tsp_mds_planner/tools/warmup.py).

VENV_DIR="$PWD/.venv"
VENV_EXTRAS='ros,test,plot,bench'

_venv_python_ok() {
  # A venv is reusable if its interpreter runs and is new enough (a moved or broken venv is not).
  [[ -x "$VENV_DIR/bin/python" ]] &&
    "$VENV_DIR/bin/python" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null
}

_venv_find_python() {
  # First of python3.12, python3.11 that actually runs (a pyenv shim may exist without it).
  local candidate
  for candidate in python3.12 python3.11; do
    if command -v "$candidate" >/dev/null 2>&1 &&
        "$candidate" -c 'import sys, venv' >/dev/null 2>&1; then
      echo "$candidate"
      return 0
    fi
  done
  return 1
}

_venv_setup() {
  if ! _venv_python_ok; then
    local python
    if ! python="$(_venv_find_python)"; then
      echo 'error: neither python3.12 nor python3.11 (with the venv module) was found' >&2
      return 1
    fi
    echo "creating $VENV_DIR with $python ($("$python" --version 2>&1))" >&2
    rm -rf "$VENV_DIR"
    "$python" -m venv "$VENV_DIR" || {
      echo "error: '$python -m venv' failed (on Debian: apt-get install ${python}-venv)" >&2
      return 1
    }
  fi

  local stamp
  stamp="$VENV_DIR/.installed-$(cat setup.py package.xml | sha256sum | cut -c1-16)"
  if [[ ! -e "$stamp" ]]; then
    # Editable installs of a setup.py project need pip >= 21.3; upgrade only an older pip.
    if ! "$VENV_DIR/bin/python" -c \
        'import sys, pip; sys.exit(tuple(map(int, pip.__version__.split(".")[:2])) < (23, 0))'; then
      "$VENV_DIR/bin/python" -m pip install --quiet --upgrade pip
    fi
    echo "installing the package into $VENV_DIR (extras: $VENV_EXTRAS)" >&2
    "$VENV_DIR/bin/python" -m pip install --quiet --disable-pip-version-check \
      --progress-bar off -e ".[$VENV_EXTRAS]"
    rm -f "$VENV_DIR"/.installed-*
    touch "$stamp"
    # Fill numba's on-disk kernel cache now, so no first request pays for compilation.
    echo 'compiling the numba kernels into their on-disk cache (tsp_mds_warmup)' >&2
    "$VENV_DIR/bin/tsp_mds_warmup" >&2 ||
      echo 'warning: tsp_mds_warmup failed; the first request will compile the kernels' >&2
  fi

  export VIRTUAL_ENV="$VENV_DIR"
  export PATH="$VENV_DIR/bin:$PATH"
}

_venv_setup
