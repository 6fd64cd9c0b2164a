#!/usr/bin/env bash
# A throwaway PostgreSQL server for the sweep tests (tests/test_sweep.py).
#
#   url=$(bash scripts/postgres.sh start DIR)   # prints the SQLAlchemy URL of a fresh database
#   bash scripts/postgres.sh stop DIR           # stops the server and deletes DIR
#
# The cluster lives in DIR (initdb, trust auth, fsync off) and listens on a unix socket in DIR only
# (no TCP); the server's user must be able to traverse DIR's parents. Root runs the server as the
# ``postgres`` user (initdb and postgres refuse root); anyone else runs it as themselves. When no PostgreSQL binaries are found and we are root with
# apt-get, the Debian package is installed first (quick no-op once installed). Progress goes to
# stderr; a non-zero exit means no server was started (the caller decides whether that is fatal).
set -euo pipefail

DB="${SLUNGLOAD_TEST_POSTGRES_DB:-slungload_test}"

log() { echo "postgres.sh: $*" >&2; }

find_bindir() {
    local dir
    if command -v pg_config >/dev/null 2>&1; then
        dir="$(pg_config --bindir 2>/dev/null || true)"
        if [ -x "$dir/initdb" ] && [ -x "$dir/pg_ctl" ]; then echo "$dir"; return 0; fi
    fi
    for dir in $(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V -r); do
        if [ -x "$dir/initdb" ] && [ -x "$dir/pg_ctl" ]; then echo "$dir"; return 0; fi
    done
    if command -v initdb >/dev/null 2>&1 && command -v pg_ctl >/dev/null 2>&1; then
        dirname "$(readlink -f "$(command -v initdb)")"; return 0
    fi
    return 1
}

install_postgres() {
    if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null 2>&1; then
        log "no PostgreSQL binaries (initdb, pg_ctl) found, and cannot apt-get install them (needs root and apt)"
        return 1
    fi
    log "installing the Debian postgresql package"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >&2
    apt-get install -y -qq --no-install-recommends postgresql >&2
}

# as_owner CMD...: run CMD as the cluster's owner (postgres when we are root)
as_owner() {
    if [ "$(id -u)" -eq 0 ]; then
        if command -v runuser >/dev/null 2>&1; then runuser -u postgres -- "$@"; else su postgres -s /bin/sh -c "$(printf '%q ' "$@")"; fi
    else
        "$@"
    fi
}

start() {
    local dir="$1" bindir
    bindir="$(find_bindir)" || { install_postgres && bindir="$(find_bindir)"; } || return 1
    if [ "$(id -u)" -eq 0 ] && ! id postgres >/dev/null 2>&1; then
        log "running as root but there is no postgres user to run the server as"
        return 1
    fi
    mkdir -p "$dir"
    dir="$(cd "$dir" && pwd)"
    mkdir -p "$dir/data" "$dir/socket"
    if [ "$(id -u)" -eq 0 ]; then
        chown -R postgres "$dir"
        as_owner test -x "$dir" || { log "the postgres user cannot reach $dir (make its parents traversable)"; return 1; }
    fi
    as_owner "$bindir/initdb" -D "$dir/data" --username=postgres --auth=trust --no-sync -E UTF8 >"$dir/initdb.log" 2>&1 \
        || { cat "$dir/initdb.log" >&2; return 1; }
    as_owner "$bindir/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 60 \
        -o "-c listen_addresses='' -c unix_socket_directories='$dir/socket' -c fsync=off -c synchronous_commit=off -c full_page_writes=off -c max_connections=50" \
        start >&2 || { cat "$dir/server.log" >&2; return 1; }
    as_owner "$bindir/createdb" -h "$dir/socket" -U postgres "$DB" >&2
    log "server up in $dir (socket $dir/socket, database $DB, $("$bindir/postgres" --version))"
    echo "postgresql+psycopg://postgres@/$DB?host=$dir/socket"
}

stop() {
    local dir="$1" bindir
    [ -d "$dir" ] || return 0
    if [ -f "$dir/data/postmaster.pid" ] && bindir="$(find_bindir)"; then
        as_owner "$bindir/pg_ctl" -D "$dir/data" -m immediate -w stop >/dev/null 2>&1 || true
    fi
    rm -rf "$dir"
}

case "${1:-}" in
    start) [ $# -eq 2 ] || { echo "usage: $0 start DIR" >&2; exit 2; }; start "$2" ;;
    stop) [ $# -eq 2 ] || { echo "usage: $0 stop DIR" >&2; exit 2; }; stop "$2" ;;
    *) echo "usage: $0 start DIR | stop DIR" >&2; exit 2 ;;
esac
