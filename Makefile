# The two commands a newcomer needs (each sets up what it needs first):
#   make bench   the main job: stereofx bench --quick, report in out/quick/
#   make test    the whole test suite
.PHONY: bench test setup
bench:
	bash scripts/bench.sh
test:
	bash scripts/test.sh
setup:
	bash scripts/setup.sh
