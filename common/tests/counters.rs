//! `AgentCounters` is defined once: its names, its array form and its JSON
//! agree with each other.

use swarm_common::results::AgentCounters;

#[test]
fn names_array_and_json_follow_from_one_definition() {
    let values: [u64; AgentCounters::COUNT] = std::array::from_fn(|i| 10 + i as u64);
    let c = AgentCounters::from_array(values);
    assert_eq!(c.to_array(), values, "array round trip");
    let json = serde_json::to_value(c).unwrap();
    let object = json.as_object().unwrap();
    assert_eq!(object.len(), AgentCounters::COUNT);
    for (i, name) in AgentCounters::NAMES.iter().enumerate() {
        assert_eq!(object[*name], 10 + i as u64, "{name} is field {i}");
    }
    assert_eq!(c.fixes_fused, 16, "wire order: fixes_fused is the 7th");
}
