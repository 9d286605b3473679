#!/usr/bin/env bash
# A throwaway PostgreSQL server for the test suite, idempotent.
#
#   source scripts/postgres.sh         # start (or reuse) it and export HARP_TEST_DATABASE_URL
#   eval "$(scripts/postgres.sh)"      # the same from a script run as a command
#   scripts/postgres.sh stop | status  # stop it / say whether it runs
#
# Installs Debian's postgresql packages when no server binaries are found (as root, after apt-get update),
# initializes a cluster in HARP_PG_DIR (default /tmp/harp-pg-<hash of this checkout>, outside the
# repository so the server's user can reach it), starts it on a free loopback port with trust
# authentication and durability off (fsync, synchronous commit: it holds test data only), creates the
# database harp_test and exports HARP_TEST_DATABASE_URL=postgresql+psycopg://postgres@127.0.0.1:<port>/harp_test.
# Root cannot run postgres: as root the server runs as the `postgres` user (created if missing).

_harp_pg_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
HARP_PG_DIR="${HARP_PG_DIR:-/tmp/harp-pg-$(printf '%s' "$_harp_pg_root" | sha256sum | cut -c1-12)}"
HARP_PG_DB="${HARP_PG_DB:-harp_test}"

_harp_pg_log() { echo "postgres.sh: $*" >&2; }

_harp_pg_bin() {
  if [ -n "${HARP_PG_BIN:-}" ]; then echo "$HARP_PG_BIN"; return 0; fi
  local dir
  dir="$(printf '%s\n' /usr/lib/postgresql/*/bin | sort -V | tail -n 1)"  # the newest installed version
  [ -x "$dir/initdb" ] && [ -x "$dir/pg_ctl" ] && echo "$dir"
}

_harp_pg_install() {
  if [ "$(id -u)" -ne 0 ]; then
    _harp_pg_log "no PostgreSQL server binaries under /usr/lib/postgresql/*/bin; as root run:"
    _harp_pg_log "  apt-get update && apt-get install -y postgresql"
    return 1
  fi
  _harp_pg_log "installing Debian's postgresql packages"
  apt-get update -qq >&2
  # postgresql-common first, told not to create and start a default cluster on port 5432.
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql-common >&2
  if [ -f /etc/postgresql-common/createcluster.conf ]; then
    sed -i 's/^#\?\s*create_main_cluster\s*=.*/create_main_cluster = false/' /etc/postgresql-common/createcluster.conf
  fi
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql >&2
}

# Run a PostgreSQL program as the server's user (the `postgres` user when we are root), from / so that
# user never needs to enter the caller's working directory.
_harp_pg_as() {
  if [ "$(id -u)" -eq 0 ]; then
    (cd / && runuser -u postgres -- "$@")
  else
    "$@"
  fi
}

_harp_pg_user() {
  [ "$(id -u)" -ne 0 ] && return 0
  id postgres >/dev/null 2>&1 && return 0
  _harp_pg_log "creating the system user postgres"
  useradd --system --user-group --no-create-home --home-dir /nonexistent --shell /usr/sbin/nologin postgres
}

_harp_pg_free_port() {
  python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1]); s.close()'
}

_harp_pg_running() {
  local bin="$1"
  [ -f "$HARP_PG_DIR/data/PG_VERSION" ] && _harp_pg_as "$bin/pg_ctl" -D "$HARP_PG_DIR/data" status >/dev/null 2>&1
}

_harp_pg_init() {
  local bin="$1"
  mkdir -p "$HARP_PG_DIR"
  [ "$(id -u)" -eq 0 ] && chown postgres:postgres "$HARP_PG_DIR"
  chmod 700 "$HARP_PG_DIR"
  if [ ! -f "$HARP_PG_DIR/data/PG_VERSION" ]; then
    _harp_pg_log "initializing a cluster in $HARP_PG_DIR/data"
    rm -rf "$HARP_PG_DIR/data"
    _harp_pg_as "$bin/initdb" -D "$HARP_PG_DIR/data" -U postgres --auth=trust -E UTF8 --no-locale --no-sync >/dev/null
  fi
}

_harp_pg_start() {
  local bin="$1" port
  port="$(_harp_pg_free_port)"
  _harp_pg_log "starting PostgreSQL ($bin) on 127.0.0.1:$port"
  _harp_pg_as "$bin/pg_ctl" -D "$HARP_PG_DIR/data" -l "$HARP_PG_DIR/server.log" -w -t 60 \
    -o "-c listen_addresses=127.0.0.1 -p $port -k $HARP_PG_DIR -c fsync=off -c synchronous_commit=off -c full_page_writes=off" \
    start >/dev/null || { tail -n 20 "$HARP_PG_DIR/server.log" >&2; return 1; }
}

_harp_pg_port() {
  # The running server's port: line 4 of postmaster.pid.
  sed -n 4p "$HARP_PG_DIR/data/postmaster.pid"
}

_harp_pg_createdb() {
  local bin="$1" port="$2"
  local exists
  exists="$("$bin/psql" -h 127.0.0.1 -p "$port" -U postgres -d postgres -tAc \
    "SELECT 1 FROM pg_database WHERE datname = '$HARP_PG_DB'")"
  if [ "$exists" != "1" ]; then
    "$bin/createdb" -h 127.0.0.1 -p "$port" -U postgres "$HARP_PG_DB"
  fi
}

harp_pg_up() {
  local bin port
  bin="$(_harp_pg_bin)" || true
  if [ -z "$bin" ]; then
    _harp_pg_install || return 1
    bin="$(_harp_pg_bin)" || { _harp_pg_log "PostgreSQL binaries still missing after install"; return 1; }
  fi
  _harp_pg_user || return 1
  HARP_PG_STARTED=0
  if ! _harp_pg_running "$bin"; then
    _harp_pg_init "$bin" || return 1
    _harp_pg_start "$bin" || return 1
    HARP_PG_STARTED=1  # this call started it (the test command then stops it when the suite ends)
  fi
  port="$(_harp_pg_port)"
  [ -n "$port" ] || { _harp_pg_log "cannot read the server's port from $HARP_PG_DIR/data/postmaster.pid"; return 1; }
  _harp_pg_createdb "$bin" "$port" || return 1
  export HARP_TEST_DATABASE_URL="postgresql+psycopg://postgres@127.0.0.1:$port/$HARP_PG_DB"
  _harp_pg_log "HARP_TEST_DATABASE_URL=$HARP_TEST_DATABASE_URL"
}

harp_pg_stop() {
  local bin
  bin="$(_harp_pg_bin)" || return 0
  if _harp_pg_running "$bin"; then
    _harp_pg_as "$bin/pg_ctl" -D "$HARP_PG_DIR/data" -m fast -w stop >/dev/null
    _harp_pg_log "stopped the server in $HARP_PG_DIR"
  fi
}

harp_pg_status() {
  local bin
  bin="$(_harp_pg_bin)" || { echo "not installed"; return 3; }
  if _harp_pg_running "$bin"; then
    echo "running on 127.0.0.1:$(_harp_pg_port) (cluster $HARP_PG_DIR/data)"
  else
    echo "stopped (cluster $HARP_PG_DIR/data)"
    return 3
  fi
}

if [ "${BASH_SOURCE[0]}" = "$0" ]; then
  set -euo pipefail
  case "${1:-start}" in
    start) harp_pg_up && echo "export HARP_TEST_DATABASE_URL='$HARP_TEST_DATABASE_URL'" ;;
    stop) harp_pg_stop ;;
    status) harp_pg_status ;;
    *) echo "usage: $0 [start|stop|status]" >&2; exit 2 ;;
  esac
else
  harp_pg_up
fi
