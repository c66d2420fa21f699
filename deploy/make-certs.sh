#!/bin/sh
# A CA and the certificates of deploy/'s three-site layout, with openssl (EC P-256, PKCS#8 keys,
# each certificate good for both ends of a link: serverAuth + clientAuth).
#
#   deploy/make-certs.sh OUT_DIR
#
# Host names (the subjectAltName that verify_name_on_connect checks) and the operator's
# identity come from the environment:
#   CONTROL_HOST          control site's router (the service)   [control.example.net]
#   OPERATOR_ROUTER_HOST  operator site's router                 [operator-router.example.net]
#                         (an IP address here becomes an IP: subjectAltName by itself)
#   CONTROL_SAN, OPERATOR_ROUTER_SAN   the whole subjectAltName instead, when the routers are
#                         reached by several names (e.g. IP:10.0.0.1,DNS:ctl)
#   OPERATOR              the authorised operator's common name  [operator-alice]
#   DAYS                  validity of the site/operator certificates [365]
# The common names (control-site, operator-site, robot-site, $OPERATOR) are the identities the
# access-control rules of the JSON5 files name. Keep ca-key.pem offline; copy to each machine
# only ca.pem and its own certificate and key.
#
# It also makes the plan signing pair (Ed25519): plan-signing-key.pem for the control site's
# service only (security.plan_signing_key), plan-signing.pub.pem for the robot site's bridge
# (--plan-key). The same as `service keygen`.
set -eu
out=${1:?usage: make-certs.sh OUT_DIR}
CONTROL_HOST=${CONTROL_HOST:-control.example.net}
OPERATOR_ROUTER_HOST=${OPERATOR_ROUTER_HOST:-operator-router.example.net}
OPERATOR=${OPERATOR:-operator-alice}
DAYS=${DAYS:-365}
# A host given as an IPv4 or IPv6 address is named by an IP: entry, a name by a DNS: entry.
san_of() {
  case $1 in
    *[!0-9.]*) case $1 in *:*) echo "IP:$1" ;; *) echo "DNS:$1" ;; esac ;;
    *) echo "IP:$1" ;;
  esac
}
CONTROL_SAN=${CONTROL_SAN:-$(san_of "$CONTROL_HOST")}
OPERATOR_ROUTER_SAN=${OPERATOR_ROUTER_SAN:-$(san_of "$OPERATOR_ROUTER_HOST")}
mkdir -p "$out"
cd "$out"
ec="-newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes"
# shellcheck disable=SC2086
openssl req -x509 $ec -keyout ca-key.pem -out ca.pem -days 3650 -subj "/CN=skillctl CA" \
  -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
  2>/dev/null
leaf() {
  cn=$1
  san=$2
  # shellcheck disable=SC2086
  openssl req $ec -keyout "$cn-key.pem" -out "$cn.csr" -subj "/CN=$cn" 2>/dev/null
  printf 'basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\nsubjectAltName=%s\n' \
    "$san" >"$cn.ext"
  openssl x509 -req -in "$cn.csr" -CA ca.pem -CAkey ca-key.pem -CAcreateserial \
    -out "$cn.pem" -days "$DAYS" -extfile "$cn.ext" 2>/dev/null
  rm -f "$cn.csr" "$cn.ext"
  echo "$out/$cn.pem"
}
leaf control-site "$CONTROL_SAN"
leaf operator-site "$OPERATOR_ROUTER_SAN"
leaf robot-site "DNS:robot-site"
leaf "$OPERATOR" "DNS:$OPERATOR"
openssl genpkey -algorithm ed25519 -out plan-signing-key.pem 2>/dev/null
chmod 600 plan-signing-key.pem
openssl pkey -in plan-signing-key.pem -pubout -out plan-signing.pub.pem 2>/dev/null
echo "$out/plan-signing-key.pem"
echo "$out/plan-signing.pub.pem"
