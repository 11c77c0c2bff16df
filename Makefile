# chebdiff: every command a user or CI needs. Each target sets up its environment first.
PY := .venv/bin/python
# The tested Blender series: .venv holds the newest (scripts/setup.sh's MAIN_SERIES), each other
# series its own .venv-bpyXY for the Blender suite. 4.2 LTS is the oldest supported.
OTHER_BLENDERS := 5.2 4.2
# pytest worker processes (pytest-xdist): one per core, at most 4 (each holds a Blender).
TEST_JOBS ?= $(shell n=$$(nproc 2>/dev/null || echo 2); echo $$(( n < 4 ? n : 4 )))
export TEST_JOBS

.PHONY: setup demo test test-fast test-blender lint extension bench clean

setup:
	@bash scripts/setup.sh

# Main job: build + install the extension into a throw-away Blender user folder,
# bake the built-in height field and render the demo to out/.
demo: setup
	$(PY) scripts/demo.py --out out

# The lint, then every test on the newest Blender (precompute, GLSL on llvmpipe, Blender),
# then the Blender suite on each other tested series.
test: setup lint
	MESA_SHADER_CACHE_DISABLE=true $(PY) -m pytest -q -n $(TEST_JOBS) tests
	@for series in $(OTHER_BLENDERS); do bash scripts/test_blender.sh $$series || exit 1; done

test-fast: setup
	MESA_SHADER_CACHE_DISABLE=true $(PY) -m pytest -q -n $(TEST_JOBS) tests -m "not slow"

# One series' Blender suite alone: make test-blender V=4.2 (V=5.3 is the main .venv's Blender).
test-blender:
	@bash scripts/test_blender.sh $(V)

# ruff with pyproject.toml's rules (line length 120; F, E, B, I, UP).
lint: setup
	$(PY) -m ruff check .

# One zip per platform, each with the wheels of Python 3.11 (Blender 4.2-5.0) and 3.13 (5.1+).
extension: setup
	$(PY) scripts/build_extension.py --out dist --split-platforms

bench: setup
	$(PY) benchmarks/run_all.py

clean:
	rm -rf out dist build .pytest_cache
