"""Certificates for the TLS tests, made by ``openssl`` in a folder the test owns: one CA, the
daemon's certificate (for 127.0.0.1, localhost and the namespace tests' daemon address) and a
client certificate per role, each named by its common name; and a second, untrusted CA with a
client certificate of its own, for the "no valid certificate" cases."""

import subprocess
from dataclasses import dataclass
from pathlib import Path

DAEMON_CN = "envopt-daemon"
DAEMON_NAMES = "DNS:localhost,DNS:envopt-daemon,IP:127.0.0.1,IP:10.201.0.2"


@dataclass(frozen=True)
class Pair:
    cert: Path
    key: Path


def _run(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=60)


def make_ca(folder: Path, name: str) -> Pair:
    key, cert = folder / f"{name}-key.pem", folder / f"{name}.pem"
    _run("ecparam", "-name", "prime256v1", "-genkey", "-noout", "-out", str(key), cwd=folder)
    _run(
        "req", "-x509", "-new", "-key", str(key), "-out", str(cert), "-days", "2", "-subj", f"/CN={name}",
        "-addext", "basicConstraints=critical,CA:TRUE", "-addext", "keyUsage=critical,keyCertSign,cRLSign",
        cwd=folder,
    )  # fmt: skip
    return Pair(cert, key)


def make_leaf(folder: Path, ca: Pair, cn: str, names: str | None = None, client: bool = True) -> Pair:
    """A certificate for ``cn`` signed by ``ca``; ``names`` are its subjectAltNames."""
    stem = cn.replace("/", "_")
    key, csr, cert, ext = (folder / f"{stem}{s}" for s in ("-key.pem", ".csr", ".pem", ".ext"))
    _run("ecparam", "-name", "prime256v1", "-genkey", "-noout", "-out", str(key), cwd=folder)
    _run("req", "-new", "-key", str(key), "-out", str(csr), "-subj", f"/CN={cn}", cwd=folder)
    lines = ["basicConstraints=critical,CA:FALSE", "keyUsage=critical,digitalSignature",
             f"extendedKeyUsage={'clientAuth,serverAuth' if client else 'serverAuth,clientAuth'}",
             f"subjectAltName={names or 'DNS:' + stem}"]  # fmt: skip
    ext.write_text("\n".join(lines) + "\n")
    _run(
        "x509", "-req", "-in", str(csr), "-CA", str(ca.cert), "-CAkey", str(ca.key), "-CAcreateserial",
        "-out", str(cert), "-days", "2", "-extfile", str(ext),
        cwd=folder,
    )  # fmt: skip
    return Pair(cert, key)


@dataclass(frozen=True)
class Pki:
    folder: Path
    ca: Pair
    daemon: Pair
    rogue_ca: Pair

    def client(self, cn: str) -> Pair:
        """A client certificate with common name ``cn``, signed by the trusted CA (made once)."""
        p = Pair(self.folder / f"{cn}.pem", self.folder / f"{cn}-key.pem")
        return p if p.cert.exists() else make_leaf(self.folder, self.ca, cn)

    def rogue(self, cn: str) -> Pair:
        """A client certificate with common name ``cn`` signed by a CA the daemon does not trust."""
        sub = self.folder / "rogue"
        sub.mkdir(exist_ok=True)
        return make_leaf(sub, self.rogue_ca, cn)


def make_pki(folder: Path) -> Pki:
    folder.mkdir(parents=True, exist_ok=True)
    ca = make_ca(folder, "envopt-test-ca")
    daemon = make_leaf(folder, ca, DAEMON_CN, DAEMON_NAMES, client=False)
    rogue = folder / "rogue"
    rogue.mkdir(exist_ok=True)
    return Pki(folder, ca, daemon, make_ca(rogue, "rogue-ca"))
