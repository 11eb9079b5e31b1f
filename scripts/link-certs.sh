#!/usr/bin/env bash
# scripts/link-certs.sh DIR: the secrets of a two-host link, made with openssl: certificates
# for TLS with mutual authentication (link-proc --tls DIR/SIDE) and user-password files for
# Zenoh's usrpwd authentication (link-proc --users DIR/SIDE/users).
#
#   DIR/ca/                 the link's CA (ca.pem, ca.key: keep the key off the hosts)
#   DIR/plant/              the plant host's:       ca.pem, cert.pem, key.pem, users
#   DIR/controller/         the controller host's:  ca.pem, cert.pem, key.pem, users
#   DIR/stranger/           signed by ANOTHER CA, and a users file with the controller's user
#                           but another password (for the stranger tests): refused by both sides
#
# A users file has one user:password a line: the first is the side's own (what it presents
# when it connects), and every line is a user it lets in. Passwords are 32 random hex digits.
# Each host gets only its own directory. Certificates are valid for 825 days, EC P-256.
set -euo pipefail
dir=${1:?usage: scripts/link-certs.sh DIR}
command -v openssl >/dev/null || { echo "link-certs.sh: openssl is needed" >&2; exit 2; }
mkdir -p "$dir"
cd "$dir"

ca() { # ca NAME SUBJECT
    mkdir -p "$1"
    openssl ecparam -name prime256v1 -genkey -noout -out "$1/ca.key"
    openssl req -x509 -new -key "$1/ca.key" -sha256 -days 825 -subj "/CN=$2" -out "$1/ca.pem" \
        -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign"
}
leaf() { # leaf CA_DIR OUT_DIR CN
    mkdir -p "$2"
    openssl ecparam -name prime256v1 -genkey -noout -out "$2/key.ec"
    # rustls reads PKCS#8 keys.
    openssl pkcs8 -topk8 -nocrypt -in "$2/key.ec" -out "$2/key.pem"
    rm -f "$2/key.ec"
    openssl req -new -key "$2/key.pem" -subj "/CN=$3" -out "$2/req.csr"
    printf 'basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\nsubjectAltName=DNS:%s,DNS:localhost,IP:127.0.0.1\n' "$3" > "$2/ext.cnf"
    openssl x509 -req -in "$2/req.csr" -CA "$1/ca.pem" -CAkey "$1/ca.key" -CAcreateserial -days 825 -sha256 \
        -extfile "$2/ext.cnf" -out "$2/cert.pem" 2>/dev/null
    rm -f "$2/req.csr" "$2/ext.cnf"
    cp "$1/ca.pem" "$2/ca.pem"
    chmod 600 "$2/key.pem"
}

ca ca "tsm-rt link CA"
leaf ca plant tsm-rt-plant
leaf ca controller tsm-rt-controller
# A stranger: its own CA, which it trusts, and a certificate from it.
ca stranger-ca "not the tsm-rt link CA"
leaf stranger-ca stranger tsm-rt-stranger
# The users files (mode 600): each side's own line first, then the other's.
users() { # users OUT_DIR LINE...
    local out=$1; shift
    (umask 077; printf '%s\n' "$@" > "$out/users")
}
plant_pw=$(openssl rand -hex 16); controller_pw=$(openssl rand -hex 16)
users plant "plant:$plant_pw" "controller:$controller_pw"
users controller "controller:$controller_pw" "plant:$plant_pw"
users stranger "controller:$(openssl rand -hex 16)"
echo "link-certs.sh: wrote $dir/{plant,controller,stranger}/ (ca.pem cert.pem key.pem users)"
