# shellcheck shell=bash
# Source me: activates the gdpsr venv and workspace, and keeps DDS discovery on this machine.
#
#   source scripts/env.sh
#
# Runs scripts/setup first if the workspace is not built (set GDPSR_SKIP_SETUP=1 to skip).
_gdpsr_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [[ "${GDPSR_SKIP_SETUP:-0}" != 1 ]]; then
  "$_gdpsr_root/scripts/setup" || return 1 2>/dev/null || exit 1
fi
# shellcheck disable=SC1091
source "$_gdpsr_root/.venv/bin/activate"
# colcon's setup scripts read unset variables; relax nounset while sourcing them.
_gdpsr_opts="$-"; set +u
export AMENT_PREFIX_PATH="$_gdpsr_root/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$_gdpsr_root/.venv${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
# shellcheck disable=SC1091
source "$_gdpsr_root/install/setup.bash"
[[ "$_gdpsr_opts" == *u* ]] && set -u
# The one place the import path is set: the Python packages come from the source tree (the code
# the installed nodes run, without a rebuild after an edit; worker processes inherit it), the
# generated gdpsr_msgs from install/.
_gdpsr_src="$_gdpsr_root/src/gdpsr_agent:$_gdpsr_root/src/gdpsr_env"
case ":${PYTHONPATH:-}:" in
  *":$_gdpsr_src:"*) ;;
  *) export PYTHONPATH="$_gdpsr_src${PYTHONPATH:+:$PYTHONPATH}" ;;
esac
# DDS stays on loopback unless the user chose otherwise.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export GDPSR_ROOT="$_gdpsr_root"
unset _gdpsr_root _gdpsr_opts _gdpsr_src
