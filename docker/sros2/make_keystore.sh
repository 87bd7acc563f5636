#!/bin/bash
# Create an SROS2 keystore for the mpmpc graph: a CA, one enclave per node with the permissions of
# docker/sros2/policy.xml (only the controller may publish /stabilizer/valve_command).
#   docker/sros2/make_keystore.sh [KEYSTORE]        (default /ws/keystore; needs ros-jazzy-sros2)
# Then run with
#   ROS_SECURITY_KEYSTORE=KEYSTORE ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce
# and each node process with its enclave: --ros-args --enclave /mpmpc/<node> (mpmpc-launch passes it
# when ROS_SECURITY_ENABLE is true). The keystore's private keys must stay readable by the graph's user only.
set -euo pipefail
keystore=${1:-/ws/keystore}
policy=$(dirname "$(readlink -f "$0")")/policy.xml
ros2 security create_keystore "$keystore"
for enclave in ship_sim predictor stabilizer_controller hdu_plant launcher; do
    ros2 security create_enclave "$keystore" "/mpmpc/$enclave"
done
# create_enclave signs a permissive default; the policy replaces every enclave's permissions.
ros2 security create_permission "$keystore" /mpmpc/ship_sim "$policy"
ros2 security create_permission "$keystore" /mpmpc/predictor "$policy"
ros2 security create_permission "$keystore" /mpmpc/stabilizer_controller "$policy"
ros2 security create_permission "$keystore" /mpmpc/hdu_plant "$policy"
ros2 security create_permission "$keystore" /mpmpc/launcher "$policy"
chmod -R go-rwx "$keystore"
echo "keystore $keystore: enclaves /mpmpc/{ship_sim,predictor,stabilizer_controller,hdu_plant,launcher}"
