#!/usr/bin/env bash
# A real Blender 4.2+ executable for the tests that need one (`make blender`): the headless
# batch bake (tests/blender/test_blender_binary.py) and the windowed bake under Xvfb
# (tests/blender/test_blender_window.py). The bpy module cannot run `--command` or open a
# window, so without this those tests skip.
#
# Where the executable comes from, first found:
#   1. $BLENDER, or `blender` on PATH, at 4.2 or newer: nothing to install;
#   2. apt offering blender 4.2 or newer (Debian 13, Ubuntu 24.10+): `apt-get install` it;
#   3. otherwise (Debian 12 offers 3.4): Debian 13's Blender in a chroot under
#      $CACHE/debian-13 (debootstrap, about 80 s and 1.4 GB once), run by the wrapper
#      $CACHE/bin/blender, which shows the host's data directories (/tmp, /root, /home,
#      /work, ...) inside it at the same paths. Needs root (debootstrap, unshare -m, chroot).
# Xvfb, xauth and ImageMagick's `import` (the windowed test's display and screenshots) are
# installed beside Blender (on the host, and in the chroot), where apt can.
#
# CACHE is $RADIOSITY_CACHE or ~/.cache/radiosity-baker. The last line printed is the
# executable's path; the exit status is non-zero, with the reason, when none can be had.
set -euo pipefail

CACHE="${RADIOSITY_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/radiosity-baker}"
ROOT="$CACHE/debian-13"
WRAPPER="$CACHE/bin/blender"
SUITE=trixie
MIRROR="${DEBIAN_MIRROR:-http://deb.debian.org/debian}"
# with Blender: numpy (Debian's Blender uses the system Python, and the extension bundles no
# numpy), a display for the windowed test and a screenshot tool
EXTRA="python3-numpy xvfb xauth imagemagick"

log() { printf 'blender_binary: %s\n' "$*" >&2; }
die() { log "$*"; exit 1; }

# "major minor" of a Blender executable, empty when it does not run
version_of() {
  "$1" --version 2>/dev/null | sed -n 's/^Blender \([0-9]*\)\.\([0-9]*\).*/\1 \2/p' | head -n 1
}
at_least_4_2() {  # major minor
  [ "$1" -gt 4 ] || { [ "$1" -eq 4 ] && [ "$2" -ge 2 ]; }
}
recent() {  # an executable of Blender 4.2 or newer
  local v; v="$(version_of "$1")"
  [ -n "$v" ] && at_least_4_2 $v
}
apt_install() {  # host packages, only where apt and root are there
  [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1 || return 1
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "$@" \
    >/dev/null 2>&1 || { apt-get update -qq >/dev/null 2>&1 &&
      DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "$@" \
        >/dev/null 2>&1; }
}

# 1. one already there (the chroot's wrapper included, from an earlier run)
for b in "${BLENDER:-}" "$(command -v blender || true)" "$WRAPPER"; do
  if [ -n "$b" ] && [ -x "$b" ] && recent "$b"; then
    if [ "$b" = "$WRAPPER" ]; then apt_install xvfb xauth || true
    else apt_install $EXTRA || true; fi
    echo "$b"; exit 0
  fi
done

# 2. the host's apt
if command -v apt-cache >/dev/null 2>&1; then
  cand="$(apt-cache policy blender 2>/dev/null |
    sed -n 's/^ *Candidate: *\([0-9]*\)\.\([0-9]*\).*/\1 \2/p')"
  if [ -n "$cand" ] && at_least_4_2 $cand; then
    log "installing blender ${cand/ /.} with apt"
    apt_install blender $EXTRA || die "apt-get install blender failed"
    b="$(command -v blender)"; recent "$b" || die "$b does not run"
    echo "$b"; exit 0
  fi
fi

# 3. Debian 13's Blender in a chroot
[ "$(id -u)" -eq 0 ] || die "no Blender 4.2+ here, and a chroot needs root"
command -v debootstrap >/dev/null 2>&1 || apt_install debootstrap ||
  die "debootstrap is missing and could not be installed"
if [ ! -x "$ROOT/usr/bin/blender" ]; then
  log "building a Debian 13 chroot with Blender in $ROOT (once)"
  rm -rf "$ROOT.part"
  debootstrap --variant=minbase "$SUITE" "$ROOT.part" "$MIRROR" >/dev/null ||
    die "debootstrap $SUITE from $MIRROR failed"
  cp /etc/resolv.conf "$ROOT.part/etc/resolv.conf"
  chroot "$ROOT.part" sh -c "DEBIAN_FRONTEND=noninteractive apt-get install -y -q \
    --no-install-recommends blender $EXTRA >/var/log/radiosity-blender.log 2>&1 &&
    apt-get clean" || die "apt-get install blender in the chroot failed (see $ROOT.part/var/log/radiosity-blender.log)"
  ln -sf /proc/self/mounts "$ROOT.part/etc/mtab"
  mv "$ROOT.part" "$ROOT"
fi
mkdir -p "$(dirname "$WRAPPER")"
# the wrapper, with this chroot's path in it (a quoted here-document: nothing expands now)
sed "s|@ROOT@|$ROOT|" > "$WRAPPER.part" <<'EOF'
#!/usr/bin/env bash
# Blender from the Debian 13 chroot @ROOT@ (made by scripts/blender_binary.sh), in a
# private mount namespace where the host's data directories appear at their own paths, so
# that paths on the command line and in the environment mean the same inside; it starts
# in the working directory where that is one of them.
exec unshare -m --propagation private bash -c '
  set -e
  root=$1; shift
  for d in /*/; do
    d=${d%/}
    case "$d" in
      /bin|/boot|/dev|/etc|/lib|/lib32|/lib64|/libx32|/lost+found|/proc|/run|/sbin|/sys|/usr|/var)
        continue ;;
    esac
    [ -d "$d" ] && [ ! -L "$d" ] || continue
    mkdir -p "$root$d" && mount --rbind "$d" "$root$d"
  done
  mount -t proc proc "$root/proc"
  mount --rbind /dev "$root/dev"
  exec chroot "$root" /bin/sh -c "cd \"\$1\" 2>/dev/null || cd /; shift; exec /usr/bin/blender \"\$@\"" \
    sh "$PWD" "$@"
' radiosity-blender "@ROOT@" "$@"
EOF
chmod +x "$WRAPPER.part"
mv "$WRAPPER.part" "$WRAPPER"
recent "$WRAPPER" || die "$WRAPPER does not run Blender 4.2+"
apt_install xvfb xauth || log "no Xvfb on the host: the windowed test will skip"
echo "$WRAPPER"
