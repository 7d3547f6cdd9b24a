# Source this file (bash or zsh) to use the project:   . ./env.sh
# - activates .venv (ROS 2 Jazzy from PyPI wheels + the pinned Python packages)
# - sources the colcon install space ros_ws/install (jam_interfaces, jam_sim, jam_agent, jam_bag, jam_training)
# - puts the repo's bin/ (the `jam` command) on PATH
# - ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless already set (keeps DDS traffic on this host)
# - FASTRTPS_DEFAULT_PROFILES_FILE: the project's Fast DDS defaults, unless already set
# - JAM_ROOT: this checkout, which jam's default paths (results/runs, docs) are under from any directory
# Run scripts/setup.sh first (and again after changing packages; it is a no-op when nothing changed).
if [ -n "${BASH_VERSION:-}" ]; then
    _jam_root="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
elif [ -n "${ZSH_VERSION:-}" ]; then
    _jam_root="$(cd "$(dirname "${(%):-%x}")" && pwd)"
else
    _jam_root="$(pwd)"
fi

if [ ! -x "$_jam_root/.venv/bin/python" ] || [ ! -f "$_jam_root/ros_ws/install/setup.bash" ]; then
    echo "env.sh: $_jam_root is not set up yet - run $_jam_root/scripts/setup.sh first" >&2
    unset _jam_root
    return 1
fi

# The venv's activate and colcon's setup scripts are not written for `set -u`.
case $- in *u*) _jam_nounset=1; set +u ;; *) _jam_nounset= ;; esac

. "$_jam_root/.venv/bin/activate"
if [ -n "${ZSH_VERSION:-}" ]; then
    . "$_jam_root/ros_ws/install/setup.zsh"
else
    . "$_jam_root/ros_ws/install/setup.bash"
fi
# The wheels install a ROS prefix into the venv itself (share/<pkg>/msg, ament index):
# keep it on AMENT_PREFIX_PATH, after the workspace, as /opt/ros/jazzy would be on a full install.
case ":${AMENT_PREFIX_PATH:-}:" in
    *":$VIRTUAL_ENV:"*) ;;
    *) export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:+$AMENT_PREFIX_PATH:}$VIRTUAL_ENV" ;;
esac
case ":$PATH:" in
    *":$_jam_root/bin:"*) ;;
    *) export PATH="$_jam_root/bin:$PATH" ;;
esac
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
# the checkout: jam's default paths (results/runs, docs) are under it from any directory
export JAM_ROOT="$_jam_root"
# Fast DDS defaults for lockstep rates (jam_interfaces/dds/fastdds_profiles.xml says what and why)
export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$_jam_root/ros_ws/install/jam_interfaces/share/jam_interfaces/dds/fastdds_profiles.xml}"

[ -n "$_jam_nounset" ] && set -u
unset _jam_root _jam_nounset
