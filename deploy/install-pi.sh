#!/usr/bin/env bash
# Install tof-tracker as a systemd service on 64-bit Raspberry Pi OS (or any Debian with
# systemd): a venv in /opt/tof-tracker/venv, the user tof-tracker (groups i2c, gpio), the
# config in /etc/tof-tracker, state in /var/lib/tof-tracker. Safe to run again to upgrade:
# existing config, token and state are kept.
#
#   sudo deploy/install-pi.sh [SOURCE]
#
# SOURCE is what pip installs: this checkout (default) or a wheel file; for a requirement
# such as "tof-tracker[pi]==0.1.0" set TOF_TRACKER_EXTRAS= (empty) and name the extras in it.
# Environment: TOF_TRACKER_EXTRAS (default "pi": gpiod, for LPn pins when several sensors
# share one bus); NO_START=1 installs without (re)starting the service.
set -euo pipefail

HERE=$(cd "$(dirname "$0")" && pwd)
REPO=$(cd "$HERE/.." && pwd)
SOURCE=${1:-$REPO}
EXTRAS=${TOF_TRACKER_EXTRAS-pi}
VENV=/opt/tof-tracker/venv
ETC=/etc/tof-tracker
USER_NAME=tof-tracker

say() { printf '==> %s\n' "$*"; }
die() { printf 'install-pi: %s\n' "$*" >&2; exit 1; }

[ "$(id -u)" = 0 ] || die "run it as root: sudo $0 $*"
command -v systemctl >/dev/null || die "systemd not found; run 'tof-tracker serve' yourself"

# viser's compiled dependencies have no 32-bit ARM wheels: 64-bit Pi OS is required.
arch=$(dpkg --print-architecture 2>/dev/null || uname -m)
case "$arch" in
  arm64 | aarch64 | amd64 | x86_64) ;;
  armhf | armel | armv7l | armv6l)
    die "this is a 32-bit system ($arch); install the 64-bit Raspberry Pi OS (viser needs it)" ;;
  *) say "untested architecture $arch; trying anyway" ;;
esac
python3 -c 'import sys; sys.exit(sys.version_info < (3, 11))' \
  || die "python3 is $(python3 -V 2>&1 | cut -d' ' -f2); tof-tracker needs 3.11 or newer (Pi OS bookworm has 3.11)"

missing=()
python3 -c 'import ensurepip, venv' 2>/dev/null || missing+=(python3-venv)
command -v i2cdetect >/dev/null || missing+=(i2c-tools)
if [ "${#missing[@]}" -gt 0 ]; then
  say "apt-get install ${missing[*]}"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}"
fi

say "user $USER_NAME (groups i2c, gpio)"
for group in i2c gpio; do   # Pi OS has both (udev gives them /dev/i2c-* and /dev/gpiochip*)
  getent group "$group" >/dev/null || { groupadd --system "$group"; say "created group $group"; }
done
if ! id "$USER_NAME" >/dev/null 2>&1; then
  useradd --system --user-group --home-dir /var/lib/tof-tracker --no-create-home \
          --shell /usr/sbin/nologin "$USER_NAME"
fi
usermod -a -G i2c,gpio "$USER_NAME"

say "venv $VENV"
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
"$VENV/bin/pip" install -q --upgrade pip
target=$SOURCE
[ -n "$EXTRAS" ] && target="${SOURCE}[${EXTRAS}]"
"$VENV/bin/pip" install -q --upgrade "$target"
"$VENV/bin/tof-tracker" --version

say "config $ETC"
install -d -m 0755 "$ETC"
if [ ! -e "$ETC/config.toml" ]; then
  "$VENV/bin/tof-tracker" config init "$ETC/config.toml"
  chmod 0644 "$ETC/config.toml"
  say "wrote $ETC/config.toml from the example: check the [[sensors]] poses and buses"
fi
"$VENV/bin/tof-tracker" config check "$ETC/config.toml"
if [ ! -e "$ETC/tof-tracker.env" ]; then
  token=$(python3 -c 'import secrets; print(secrets.token_urlsafe(24))')
  umask 077
  printf '# Read by systemd (root) for tof-tracker.service.\nTOF_TRACKER_HOST=0.0.0.0\nTOF_TRACKER_AUTH_TOKEN=%s\n' \
    "$token" > "$ETC/tof-tracker.env"
  umask 022
  say "wrote $ETC/tof-tracker.env: dashboard on the LAN, write token generated (read it with sudo)"
fi

say "systemd unit"
install -m 0644 "$HERE/tof-tracker.service" /etc/systemd/system/tof-tracker.service
systemctl enable tof-tracker.service >/dev/null 2>&1 \
  || { mkdir -p /etc/systemd/system/multi-user.target.wants \
       && ln -sf /etc/systemd/system/tof-tracker.service /etc/systemd/system/multi-user.target.wants/; }
if [ ! -d /run/systemd/system ]; then   # a chroot or container: enabled for the next boot
  say "systemd is not running here: enabled, not started"
  NO_START=1
else
  systemctl daemon-reload
fi
if [ "${NO_START:-0}" != 1 ]; then
  systemctl restart tof-tracker.service
  sleep 3
  systemctl --no-pager --lines=5 status tof-tracker.service || true
fi
say "done: http://$(hostname -I 2>/dev/null | cut -d' ' -f1):8000/  (logs: journalctl -u tof-tracker -f)"
