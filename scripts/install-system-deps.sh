#!/usr/bin/env bash
# System packages the Python wheels need that pip cannot install.
#   libusb-1.0-0: `import open3d` fails without libusb-1.0.so.0
#   chromium (with --test): the browser the viewer's tests drive through Playwright
#     (Playwright's own browser download needs the internet; Debian's chromium does not)
#   postgresql (with --test): the server binaries the production-instance tests use to
#     start and stop a throwaway server of their own (initdb/pg_ctl from
#     /usr/lib/postgresql/*/bin, not on PATH); the package's own `main` cluster is unused
# As root (containers, CI) they are installed with apt-get; otherwise we stop and say
# what to install (for the --test packages only a warning: their tests then skip and say
# why; with CI set the Postgres tests fail instead, so CI must install it).
set -euo pipefail

missing=()
optional=()
if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  missing+=(libusb-1.0-0)
fi
if [ "${1:-}" = "--test" ] && [ ! -x /usr/bin/chromium ]; then
  optional+=(chromium)
fi
if [ "${1:-}" = "--test" ] && ! compgen -G '/usr/lib/postgresql/*/bin/initdb' >/dev/null; then
  optional+=(postgresql)
fi
all=("${missing[@]}" "${optional[@]}")
[ ${#all[@]} -eq 0 ] && exit 0

if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1; then
  echo "installing system packages: ${all[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${all[@]}"
  exit 0
fi

for pkg in "${optional[@]}"; do
  case "$pkg" in
    chromium)
      echo "warning: /usr/bin/chromium is missing: the viewer's browser tests will skip" >&2 ;;
    postgresql)
      echo "warning: no /usr/lib/postgresql/*/bin/initdb: the Postgres tests will skip" >&2
      echo "  (and fail when CI is set)" >&2 ;;
  esac
  echo "  install it for them, e.g.  sudo apt-get install $pkg" >&2
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "error: missing system libraries: ${missing[*]}" >&2
  echo "  install them first, e.g.  sudo apt-get install ${missing[*]}" >&2
  echo "  (Fedora: dnf install libusbx; macOS: brew install libusb)" >&2
  exit 1
fi
exit 0
