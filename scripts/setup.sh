# Sourced by ./studio, ./test and .ci/run: installs what a fresh Debian
# machine lacks for the job named in $1 (studio or test), saying what and
# why, then returns. Nothing here runs twice: each step checks first.
#
#   Debian packages   through apt-get (with sudo when not root)
#   Python's qi       into the project's own virtualenv, .venv/ (never the
#                     system interpreter); CHORUS_PYTHON points at it
#
# The Rust toolchain itself (cargo, rustc) is the one thing it expects.

chorus_job="${1:-test}"
chorus_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

say() { printf '\033[1m== %s\033[0m\n' "$*" >&2; }

command -v cargo >/dev/null || {
  echo "cargo is not installed: install the Rust toolchain (https://rustup.rs), then run this again" >&2
  exit 1
}

# Package and the reason it is needed, for each job.
declare -A why=(
  [pkg-config]="the sound stack's build (alsa-sys) finds ALSA through it"
  [libasound2-dev]="ALSA's headers: rodio plays the music through cpal and ALSA"
  [mesa-vulkan-drivers]="Mesa's software Vulkan (lavapipe): the 3D view renders where there is no GPU driver"
  [libvulkan1]="the Vulkan loader wgpu opens"
  [python3-venv]="the project's virtualenv for Python's qi"
  [xvfb]="a virtual display: there is no display here, the studio opens its window in Xvfb"
  [xauth]="xvfb-run's display authority"
  [faketime]="the clock tests run robots on shifted and drifting clocks (libfaketime)"
  [mosquitto]="chorus bench server measures an MQTT broker beside the quorum server (its test too)"
)
packages=(pkg-config libasound2-dev mesa-vulkan-drivers libvulkan1)
if [ "$chorus_job" = test ]; then
  packages+=(faketime mosquitto)
fi
if [ "$chorus_job" = studio ] && [ -z "${DISPLAY:-}" ] && [ -z "${WAYLAND_DISPLAY:-}" ]; then
  packages+=(xvfb xauth)
fi

installed() { dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q "install ok installed"; }

apt_install() {
  local sudo=()
  if [ "$(id -u)" -ne 0 ]; then
    command -v sudo >/dev/null || { echo "not root and no sudo: install ${*} by hand" >&2; exit 1; }
    sudo=(sudo)
  fi
  if [ -z "${chorus_apt_updated:-}" ]; then
    "${sudo[@]}" apt-get update -qq
    chorus_apt_updated=1
  fi
  "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "$@" >/dev/null
}

if command -v dpkg-query >/dev/null; then
  missing=()
  for p in "${packages[@]}"; do installed "$p" || missing+=("$p"); done
  if [ "${#missing[@]}" -gt 0 ]; then
    say "installing Debian packages:"
    for p in "${missing[@]}"; do echo "     $p: ${why[$p]}" >&2; done
    apt_install "${missing[@]}"
  fi
else
  echo "not a Debian machine: install by hand the equivalents of ${packages[*]}" >&2
fi

# libqi's Python binding: the NAO tests host a virtual NAO on it and the
# robot agent's NAOqi bridge runs on it. Only the tests need it here.
if [ "$chorus_job" = test ]; then
  venv="$chorus_root/.venv"
  if ! "$venv/bin/python" -c "import qi" 2>/dev/null; then
    say "installing Python's qi 3.1.5 into $venv (the NAO tests host a virtual NAO on it)"
    if ! python3 -m venv "$venv" 2>/dev/null; then
      installed python3-venv || { echo "     python3-venv: ${why[python3-venv]}" >&2; apt_install python3-venv; }
      rm -rf "$venv"
      python3 -m venv "$venv"
    fi
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check "qi==3.1.5"
  fi
  export CHORUS_PYTHON="$venv/bin/python"
fi
