schema_version: '1'
kind: evaluation_scenario
name: [1]
plant: giat
mismatch: {a: 1}
