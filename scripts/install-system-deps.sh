#!/usr/bin/env bash
# Installs the Debian packages the build and the test suite need when they are missing and we are root.
# Chromium (Debian's build, /usr/bin/chromium) drives the GUI tests through Playwright; no
# browser is ever downloaded by a test tool.
set -euo pipefail
needed=()
command -v chromium >/dev/null 2>&1 || needed+=(chromium)
command -v node >/dev/null 2>&1 || needed+=(nodejs npm)
# the C extension collector/_jpegscan.c is compiled at `pip install`: a C compiler and Python.h
command -v gcc >/dev/null 2>&1 || needed+=(gcc)
python3 -c 'import pathlib, sys, sysconfig; sys.exit(not pathlib.Path(sysconfig.get_paths()["include"], "Python.h").is_file())' \
    || needed+=(python3-dev)
if [ ${#needed[@]} -eq 0 ]; then
    exit 0
fi
if [ "$(id -u)" -ne 0 ]; then
    echo "missing system packages: ${needed[*]} (run as root, or: sudo apt-get install ${needed[*]})" >&2
    exit 0
fi
echo "installing system packages: ${needed[*]}"
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends "${needed[@]}" >/dev/null
