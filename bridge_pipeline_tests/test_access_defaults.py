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
