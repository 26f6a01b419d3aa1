"""deploy/: the cluster launcher config passes Ray's own validation and starts the venv's Ray
with the dashboard on loopback; the `ray submit` entry script, run by a Python that cannot
import boss (as `ray submit` does on the head), runs itself again with the venv's Python."""

import os
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SYSTEM_PYTHON = shutil.which("python3", path="/usr/bin:/bin")


def test_the_cluster_config_passes_rays_validation_and_uses_the_venvs_ray():
    from ray.autoscaler._private.util import prepare_config, validate_config

    config = yaml.safe_load((ROOT / "deploy" / "cluster.yaml").read_text())
    validate_config(prepare_config(config))  # what `ray up` does first
    commands = config["head_start_ray_commands"] + config["worker_start_ray_commands"]
    assert all(c.split()[0] == "~/boss/.venv/bin/ray" for c in commands), commands
    head = " ".join(config["head_start_ray_commands"])
    assert "--dashboard-host=127.0.0.1" in head and "0.0.0.0" not in head
    assert config["file_mounts"] == {"~/boss": "."} and ".venv" in config["rsync_exclude"]
    assert config["auth_mode"] == "token"


def _system_python_lacks_boss() -> bool:
    if SYSTEM_PYTHON is None:
        return False
    probe = subprocess.run([SYSTEM_PYTHON, "-c", "import boss"], capture_output=True,
                           env={"PATH": "/usr/bin:/bin"})
    return probe.returncode != 0


@pytest.mark.skipif(not _system_python_lacks_boss(), reason="needs a Python without boss")
def test_the_submit_script_runs_itself_again_with_the_venvs_python(tmp_path):
    copied = tmp_path / "submit.py"  # where `ray submit` puts it: outside the repository
    shutil.copy(ROOT / "deploy" / "submit.py", copied)
    env = {"PATH": "/usr/bin:/bin", "BOSS_HOME": str(ROOT), "HF_HUB_OFFLINE": "1",
           "HOME": os.environ.get("HOME", "/root")}
    helped = subprocess.run([SYSTEM_PYTHON, str(copied), "--help"], capture_output=True,
                            text=True, env=env, timeout=120)
    assert helped.returncode == 0, helped.stderr[-2000:]
    assert "usage: boss bootstrap" in helped.stdout and "--ray-address" in helped.stdout
    missing = subprocess.run([SYSTEM_PYTHON, str(copied), "--help"], capture_output=True,
                             text=True, env={**env, "BOSS_HOME": str(tmp_path / "nowhere")},
                             timeout=60)
    assert missing.returncode == 1 and "install.sh" in missing.stderr
    assert len(missing.stderr.strip().splitlines()) == 1


def _unknown_fields(value, schema: dict, path: str = "") -> list[str]:
    """Fields the schema does not declare (what `kubectl apply --validate=strict` refuses;
    JSON Schema alone lets them through, and Kubernetes would silently drop them)."""
    if isinstance(value, dict) and "properties" in schema:
        found = []
        for key, item in value.items():
            if key not in schema["properties"]:
                if not schema.get("additionalProperties"):
                    found.append(f"{path}.{key}")
                continue
            found += _unknown_fields(item, schema["properties"][key], f"{path}.{key}")
        return found
    if isinstance(value, list) and "items" in schema:
        return [f for i, item in enumerate(value)
                for f in _unknown_fields(item, schema["items"], f"{path}[{i}]")]
    return []


def test_the_kuberay_rayjob_manifest_matches_the_rayjob_schema():
    """Against the RayJob CRD of KubeRay v1.7.0-rc.0-5-gfeeaf72fa (vendored, gzipped)."""
    import gzip

    import jsonschema

    crd = yaml.safe_load(gzip.open(ROOT / "tests" / "data" / "kuberay" / "ray.io_rayjobs.yaml.gz"))
    (version,) = [v for v in crd["spec"]["versions"] if v["name"] == "v1"]
    schema = version["schema"]["openAPIV3Schema"]
    manifest = yaml.safe_load((ROOT / "deploy" / "rayjob.yaml").read_text())
    assert manifest["apiVersion"] == "ray.io/v1" and manifest["kind"] == "RayJob"
    jsonschema.validate(manifest, schema)
    assert _unknown_fields(manifest, schema) == []
    spec = manifest["spec"]
    assert spec["rayClusterSpec"]["authOptions"]["mode"] == "token"
    assert "--resume-auto" in spec["entrypoint"] and "deploy/submit.py" in spec["entrypoint"]
    typo = {**manifest, "spec": {**spec, "entrypoints": spec["entrypoint"]}}
    assert _unknown_fields(typo, schema) == [".spec.entrypoints"]
    wrong = {**manifest, "spec": {**spec, "backoffLimit": "three"}}
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(wrong, schema)
