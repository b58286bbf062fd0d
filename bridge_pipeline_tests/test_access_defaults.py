"""The webserver listens on loopback unless someone configures otherwise."""

import re

from bridge_pipeline_tests.conftest import PROJECT_ROOT


def test_make_ui_binds_loopback_by_default():
    text = (PROJECT_ROOT / "Makefile").read_text(encoding="utf-8")
    assert re.search(r"^UI_HOST \?= 127\.0\.0\.1$", text, re.M)
    (ui,) = re.findall(r"^\t.*dagster dev.*$", text, re.M)
    assert "-h $(UI_HOST)" in ui


def test_docker_image_binds_loopback_unless_told():
    text = (PROJECT_ROOT / "Dockerfile").read_text(encoding="utf-8")
    assert re.search(r"^ENV BRIDGE_PIPELINE_UI_HOST=127\.0\.0\.1$", text, re.M)
    (cmd,) = re.findall(r"^CMD .*$", text, re.M)
    assert '-h \\"$BRIDGE_PIPELINE_UI_HOST\\"' in cmd and "0.0.0.0" not in cmd


def test_the_image_runs_as_an_unprivileged_user():
    text = (PROJECT_ROOT / "Dockerfile").read_text(encoding="utf-8")
    users = re.findall(r"^USER\s+(\S+)\s*$", text, re.M)
    assert users, "the image must not run as root"
    uid = users[-1].split(":")[0]
    assert uid.isdigit() and int(uid) >= 1000  # numeric: runAsNonRoot can check it
    assert text.index(f"USER {users[-1]}") < text.index("\nCMD ")


def test_production_docs_never_expose_the_webserver_without_a_login():
    # The webserver has no login: production docs bind it to loopback and put an
    # authenticated proxy in front; 0.0.0.0 appears only inside a container whose port is
    # published on the host's loopback.
    for doc in ("docs/deployment.md", "docs/operations.md"):
        for line in (PROJECT_ROOT / doc).read_text(encoding="utf-8").splitlines():
            if re.search(r"dagster-webserver[^\n]*-h 0\.0\.0\.0", line):
                raise AssertionError(f"{doc}: {line.strip()}")
            if "BRIDGE_PIPELINE_UI_HOST=0.0.0.0" in line:
                assert "-p 127.0.0.1:" in line, f"{doc}: {line.strip()}"
    conf = (PROJECT_ROOT / "deploy" / "nginx" / "bridge-pipeline.conf").read_text(encoding="utf-8")
    assert "auth_basic_user_file" in conf and "proxy_pass http://127.0.0.1:3000" in conf
    assert "proxy_set_header Upgrade $http_upgrade" in conf
