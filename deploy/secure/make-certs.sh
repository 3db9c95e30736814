#!/usr/bin/env bash
# make-certs.sh: a CA and one certificate per role for the secured deployment (deploy/secure/,
# deploy/README.md section 6). The router's access_control names each party by its
# certificate's common name (CN):
#   router                       the Zenoh router (server certificate; SAN = the names clients dial)
#   tracker                      the tracking lighthoused
#   forwarder-<gateway-id>       one per gateway host (may put only lighthouse/gateway/<id>/**)
#   viewer                       read-only clients (lighthouse sub / status / view)
#
# usage: make-certs.sh OUT_DIR ROUTER_SAN GATEWAY_ID...
#   ROUTER_SAN: the subjectAltName of the router, e.g. "DNS:router.lab.example,IP:10.0.0.5"
#   e.g.  deploy/secure/make-certs.sh /etc/lighthouse/pki "DNS:router.lab.example" gw1 gw2
# Keys are EC P-256 (PKCS#8), certificates SHA-256, valid 825 days; the CA key stays in
# OUT_DIR/ca.key (keep it offline). Re-running keeps an existing CA and re-issues the rest.
set -euo pipefail
if [ $# -lt 2 ]; then
  sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//'
  exit 2
fi
out=$1
san=$2
shift 2
command -v openssl >/dev/null || { echo "make-certs.sh: openssl is needed (apt-get install openssl)" >&2; exit 1; }
mkdir -p "$out"
umask 077
days=825

key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }

if [ ! -f "$out/ca.key" ]; then
  key "$out/ca.key"
  openssl req -x509 -new -key "$out/ca.key" -sha256 -days 3650 -subj "/CN=lighthouse CA" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -out "$out/ca.pem" 2>/dev/null
fi

# issue NAME CN EXTENSIONS
issue() {
  local name=$1 cn=$2 ext=$3
  key "$out/$name.key"
  openssl req -new -key "$out/$name.key" -subj "/CN=$cn" -out "$out/$name.csr" 2>/dev/null
  printf '%b' "$ext" >"$out/$name.ext"
  openssl x509 -req -in "$out/$name.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" \
    -CAcreateserial -days "$days" -sha256 -extfile "$out/$name.ext" -out "$out/$name.pem" 2>/dev/null
  rm -f "$out/$name.csr" "$out/$name.ext"
  echo "$out/$name.pem  CN=$cn"
}

client='basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=clientAuth\n'
issue router router "basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth\nsubjectAltName=$san\n"
issue tracker tracker "$client"
issue viewer viewer "$client"
for id in "$@"; do
  case $id in
    *[!A-Za-z0-9_.-]*|'') echo "make-certs.sh: gateway id '$id' must be [A-Za-z0-9_.-]+" >&2; exit 2 ;;
  esac
  issue "forwarder-$id" "forwarder-$id" "$client"
done
chmod 0644 "$out"/*.pem
echo "CA: $out/ca.pem (key $out/ca.key: keep it off the hosts)"
