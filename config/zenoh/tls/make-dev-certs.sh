#!/usr/bin/env bash
# Development certificates for the TLS example: a private CA, the router's certificate
# (names: router, localhost, 127.0.0.1) and one client certificate per process (CN = the
# process's user name). Writes into the folder given (default: this one); *.pem stays out of
# git and out of images. For real hardware use your own PKI.
#
#   config/zenoh/tls/make-dev-certs.sh [OUT_DIR]
set -euo pipefail
out=${1:-$(dirname "$0")}
mkdir -p "$out"
cd "$out"
days=365
openssl req -x509 -newkey rsa:2048 -nodes -days "$days" -subj "/CN=skillweave-dev-ca" \
    -keyout ca-key.pem -out ca.pem 2>/dev/null
issue() {  # name, subjectAltName
    openssl req -newkey rsa:2048 -nodes -subj "/CN=$1" -keyout "$1-key.pem" -out "$1.csr" 2>/dev/null
    printf 'subjectAltName=%s\nextendedKeyUsage=serverAuth,clientAuth\n' "$2" > "$1.ext"
    openssl x509 -req -in "$1.csr" -CA ca.pem -CAkey ca-key.pem -CAcreateserial -days "$days" \
        -extfile "$1.ext" -out "$1.pem" 2>/dev/null
    rm -f "$1.csr" "$1.ext"
}
issue router "DNS:router,DNS:localhost,IP:127.0.0.1"
for who in robot perception skills agent recorder viewer cli; do
    issue "$who" "DNS:$who"
done
rm -f ca.srl
echo "certificates in $(pwd)"
