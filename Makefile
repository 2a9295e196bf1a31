# Two commands on a fresh machine:  make demo   and   make test
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
STAMP   = $(VENV)/.installed

.PHONY: demo sim-demo figure test bench soak clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

# the main job: the demo mission flown in real time on the built-in MAVLink plant, then plotted
demo: $(STAMP)
	mkdir -p out
	$(BIN)/offboard fly --sitl missions/demo.yaml --log out/demo.mcap --report out/demo.json
	$(BIN)/offboard plot out/demo.mcap --out out

# the same mission in the lockstep simulator, faster than real time
sim-demo: $(STAMP)
	mkdir -p out
	$(BIN)/offboard sim missions/demo.yaml --report out/demo-sim.json --log out/demo-sim.mcap --plot out

# the README's picture: the demo mission in lockstep, plotted from its flight log, and stored
# as a small palette PNG (docs/img/demo.png)
figure: $(STAMP)
	mkdir -p out/figure docs/img
	$(BIN)/offboard sim missions/demo.yaml --quiet --log out/figure/demo.mcap
	$(BIN)/offboard plot out/figure/demo.mcap --out out/figure
	$(BIN)/python -c "from PIL import Image; Image.open('out/figure/demo_positions.png')\
	.convert('RGB').quantize(64).save('docs/img/demo.png', optimize=True)"

# three workers: the real-time flights of different files overlap (each uses a fraction of a
# core) beside the CPU-bound tests; tests/conftest.py keeps each file, and the fixed-port
# tests, in one worker
test: $(STAMP)
	$(BIN)/python -m pytest -n 3 --dist loadgroup

# every benchmark but the soak (30 minutes: make soak); one that misses its target says so
# and the rest still run; the exit status is 1 if any missed
bench: $(STAMP)
	status=0; for b in $(filter-out benchmarks/bench_soak.py,$(wildcard benchmarks/bench_*.py)); do \
		echo "== $$b"; $(BIN)/python $$b || { echo "== $$b: MISS or error"; status=1; }; done; \
		exit $$status

soak: $(STAMP)
	$(BIN)/python benchmarks/bench_soak.py --minutes 30 --vehicles 2

clean:
	rm -rf $(VENV) build *.egg-info
