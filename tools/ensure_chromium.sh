#!/usr/bin/env bash
# Make sure Debian's headless-capable Chromium is installed: the report's browser test
# (tests/test_report.py) opens results/report/index.html in it. Installs the `chromium` package
# with apt when absent and we are root; otherwise says what to install (the test then fails saying so).
set -euo pipefail
for exe in chromium chromium-browser; do
  if command -v "$exe" >/dev/null; then echo "$exe found at $(command -v "$exe")"; exit 0; fi
done
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  echo "installing Debian's chromium (for the report's browser test)"
  apt-get install -y -q --no-install-recommends chromium >/dev/null 2>&1 \
    || { apt-get update -q >/dev/null && apt-get install -y -q --no-install-recommends chromium >/dev/null; }
  exit 0
fi
echo "the report's browser test needs Chromium: run 'apt-get install chromium' as root" >&2
exit 0  # not fatal for set-up: everything else works without it
