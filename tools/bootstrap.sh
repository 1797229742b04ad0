#!/usr/bin/env bash
# System libraries volumelight needs, checked (and installed with apt when running as root):
#   libLLVM >= 16 for Dr.Jit's LLVM backend (Debian 12's default 15 aborts: "Cannot select fminimum")
#   Mesa EGL (llvmpipe) for headless OpenGL
#   --browser: Chromium, for the report's headless-browser test
#   --viewer: Xvfb, xdotool and ImageMagick, for the viewer's test (a private X server, real input)
#   --data: Debian's python3-openvdb, the only working OpenVDB reader (smoke1's converter)
set -euo pipefail

want_browser=0
want_viewer=0
want_data=0
for arg in "$@"; do
  case "$arg" in
    --browser) want_browser=1 ;;
    --viewer) want_viewer=1 ;;
    --data) want_data=1 ;;
    *) echo "bootstrap: unknown flag $arg" >&2; exit 2 ;;
  esac
done

have_llvm() {
  local f v
  for f in /usr/lib/*/libLLVM-*.so* /usr/lib/*/libLLVM.so.* /usr/lib/llvm-*/lib/libLLVM*.so* \
           /usr/local/lib/libLLVM*.so*; do
    [[ -e "$f" ]] || continue
    v=$(basename "$f" | grep -oE '[0-9]+' | head -n1)
    [[ -n "$v" && "$v" -ge 16 ]] && return 0
  done
  return 1
}
have_egl() { ldconfig -p 2>/dev/null | grep -q 'libEGL_mesa.so.0' && ldconfig -p | grep -q 'libEGL.so.1'; }
have_browser() { command -v chromium >/dev/null 2>&1; }
have() { command -v "$1" >/dev/null 2>&1; }

missing=()
have_llvm || missing+=(libllvm19)
have_egl || missing+=(libegl1 libegl-mesa0 libgl1-mesa-dri)
(( want_browser )) && ! have_browser && missing+=(chromium fonts-liberation)
if (( want_viewer )); then
  have Xvfb || missing+=(xvfb)
  have xdotool || missing+=(xdotool)
  have import || missing+=(imagemagick)
  # what glfw's bundled libglfw opens on X11 (and GLX for the window's context)
  for pair in libGLX_mesa.so.0:libglx-mesa0 libGL.so.1:libgl1 libX11.so.6:libx11-6 \
              libX11-xcb.so.1:libx11-xcb1 libXext.so.6:libxext6 libXrandr.so.2:libxrandr2 \
              libXinerama.so.1:libxinerama1 libXcursor.so.1:libxcursor1 libXi.so.6:libxi6 \
              libXrender.so.1:libxrender1 libXxf86vm.so.1:libxxf86vm1; do
    ldconfig -p 2>/dev/null | grep -q "${pair%%:*}" || missing+=("${pair##*:}")
  done
fi

(( want_data )) && ! /usr/bin/python3 -c "import pyopenvdb" >/dev/null 2>&1 && missing+=(python3-openvdb)

(( ${#missing[@]} == 0 )) && exit 0

if [[ $(id -u) -eq 0 ]] && command -v apt-get >/dev/null 2>&1; then
  echo "bootstrap: installing ${missing[*]} with apt-get" >&2
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  exit 0
fi
echo "bootstrap: missing system packages: ${missing[*]}" >&2
echo "bootstrap: install them with:  sudo apt-get update && sudo apt-get install -y ${missing[*]}" >&2
exit 1
