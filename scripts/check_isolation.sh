#!/usr/bin/env bash
# Show that the test suite keeps to itself: a fresh clone's `bash scripts/test.sh` passes while
# another ROS 2 session (a posture generator and a planner with the suite's own node names and
# services, as a colleague's test run would have) occupies the domain the suite would pick first.
#
#   bash scripts/check_isolation.sh [pytest args...]     # e.g. -x, or a test path; default: all
#
# Steps: clone this repository's HEAD into a temporary directory; fix the suite's candidate
# order (CONTACT_PLANNING_TEST_DOMAIN_SEED) and ask it which domain it would try first; start
# the intruder there (scripts/run_nodes.sh of this checkout); run the clone's scripts/test.sh
# with the same seed; then check that it passed, that it reported another domain, and that the
# intruder is still running and was asked for no plan. Exit 0 only if all holds.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"
bash "$ROOT/scripts/setup.sh" >/dev/null
# shellcheck source=/dev/null
source "$ROOT/env.sh"

clone="$(mktemp -d /tmp/check_isolation.XXXXXX)"
git clone -q "$ROOT" "$clone/repo"
seed="${CONTACT_PLANNING_TEST_DOMAIN_SEED:-isolation-$$}"
# the suite leaves out the caller's ROS_DOMAIN_ID: the same for the question and for the run
unset ROS_DOMAIN_ID CONTACT_PLANNING_TEST_DOMAIN_ID
first="$(cd "$clone/repo" && CONTACT_PLANNING_TEST_DOMAIN_SEED="$seed" python -m tests.support.ros_domain --first)"
echo "check_isolation: seed $seed; the suite would try domain $first first; occupying it"

intruder_log="$clone/intruder.log"
ROS_DOMAIN_ID="$first" ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \
  setsid bash "$ROOT/scripts/run_nodes.sh" 1 > "$intruder_log" 2>&1 &
intruder=$!
stop_intruder() {
  kill -INT -- "-$intruder" 2>/dev/null || true
  for _ in $(seq 50); do kill -0 "$intruder" 2>/dev/null || break; sleep 0.2; done
  kill -KILL -- "-$intruder" 2>/dev/null || true
}
trap stop_intruder EXIT
if ! (cd "$ROOT" && ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST python -m tests.support.ros_domain \
        --check "$first" --expect /contact_planner/plan_contacts --listen 180 >/dev/null); then
  echo "check_isolation: the intruder did not come up" >&2
  cat "$intruder_log" >&2
  exit 1
fi

suite_log="$clone/test.log"
echo "check_isolation: running the clone's scripts/test.sh (log: $suite_log)"
set +e
(cd "$clone/repo" && CONTACT_PLANNING_TEST_DOMAIN_SEED="$seed" bash scripts/test.sh "$@") > "$suite_log" 2>&1
code=$?
set -e
tail -n 5 "$suite_log"

chosen="$(sed -n 's/^ROS_DOMAIN_ID \([0-9]*\) (private.*/\1/p' "$suite_log" | head -1)"
failures=()
[ "$code" = 0 ] || failures+=("the suite failed (exit $code)")
[ -n "$chosen" ] || failures+=("the suite reported no domain")
[ "$chosen" != "$first" ] || failures+=("the suite used the occupied domain $first")
kill -0 "$intruder" 2>/dev/null || failures+=("the intruder died")
if grep -Eq '\]: plan [^ ]+:' "$intruder_log"; then failures+=("the intruder was asked for a plan"); fi
if [ "${#failures[@]}" -gt 0 ]; then
  printf 'check_isolation: FAILED: %s\n' "${failures[@]}" >&2
  exit 1
fi
echo "check_isolation: passed on domain $chosen while the intruder held domain $first"
rm -rf "$clone"
