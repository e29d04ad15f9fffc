//! `swarm ctl` requests: answered from what the launcher knows, or
//! forwarded to the world.

use super::*;

/// What to do with a `swarm ctl` request.
pub(super) enum CtlAction {
    Reply(Reply),
    /// Hand it to the world and answer with the world's answer.
    Forward(WorldCommand),
}

pub(super) fn handle_ctl(
    request: &CtlRequest,
    l: &Launcher,
    swarm: &mut Swarm,
    supervisor: &Supervisor,
) -> CtlAction {
    let scenario = l.scenario;
    let command = match request {
        CtlRequest::Status => {
            let mut reply = Reply::ok("status");
            reply.status = Some(status(l, swarm, supervisor));
            return CtlAction::Reply(reply);
        }
        CtlRequest::KillWorld => {
            let world = &mut swarm.procs[0];
            if !world.running() {
                return CtlAction::Reply(Reply::error("the world is not running"));
            }
            world.killed = Killed::OnRequest;
            Swarm::kill(world);
            return CtlAction::Reply(Reply::ok("world killed; the agents stop on their own"));
        }
        CtlRequest::World(c) => c.clone(),
    };
    let named: Vec<AgentId> = match &command {
        WorldCommand::Kill(t) | WorldCommand::Restart(t) => t.agent().into_iter().collect(),
        WorldCommand::Misbehave(id, _) | WorldCommand::Honest(id) => vec![*id],
        WorldCommand::Links(o) => o.from.iter().chain(&o.to).copied().collect(),
        WorldCommand::LinksReset | WorldCommand::Stop => Vec::new(),
    };
    if let Some(id) = named
        .into_iter()
        .find(|id| scenario.index_of(*id).is_none())
    {
        return CtlAction::Reply(Reply::error(format!(
            "robot {id} is not in this swarm (robots {:?})",
            scenario.agent_ids()
        )));
    }
    if !l.world.ticking {
        return CtlAction::Reply(Reply::error("the swarm is still starting; try again"));
    }
    CtlAction::Forward(command)
}

pub(super) fn status(l: &Launcher, swarm: &Swarm, supervisor: &Supervisor) -> Status {
    let (scenario, options) = (l.scenario, l.options);
    let live = l.world.status.as_ref();
    let starts = |name: &str| swarm.procs.iter().filter(|p| p.name == name).count() as u32;
    let running = |name: &str| {
        swarm
            .procs
            .iter()
            .rev()
            .find(|p| p.name == name)
            .filter(|p| p.running())
            .map(|p| p.child.id())
    };
    let failed = |t: Target| supervisor.records().iter().any(|r| r.id == t && r.failed);
    let loc = Target::Process(ProcessKind::Localizer);
    let processes = ["world", "camera-localizer"]
        .into_iter()
        .map(|name| ProcessStatus {
            name: name.into(),
            pid: running(name),
            alive: running(name).is_some(),
            restarts: starts(name).saturating_sub(1),
            failed: name == "camera-localizer" && failed(loc),
        })
        .collect();
    let agents = scenario
        .agent_ids()
        .into_iter()
        .enumerate()
        .map(|(i, id)| {
            let name = format!("agent-{id}");
            let report = live.and_then(|l| l.agents.get(i).cloned().flatten());
            AgentStatus {
                id,
                alive: running(&name).is_some(),
                pid: running(&name),
                mode: report
                    .as_ref()
                    .map(|r| r.mode.clone().unwrap_or_else(|| "honest".into())),
                restarts: starts(&name).saturating_sub(1),
                failed: failed(Target::Agent(id)),
                asked: report.as_ref().map(|r| r.asked.clone()).unwrap_or_default(),
                sent_to: report
                    .as_ref()
                    .map(|r| r.sent_to.clone())
                    .unwrap_or_default(),
                counters: report.as_ref().map(|r| r.counters),
                trust: report.map(|r| r.trust).unwrap_or_default(),
            }
        })
        .collect();
    Status {
        run_id: options.run_id.as_str().to_string(),
        mode: options.mode.to_string(),
        tick: live.map(|l| l.tick),
        ticks: scenario.ticks(),
        view: l.world.view_url.clone(),
        processes,
        agents,
        events: live.map(|l| l.events.clone()).unwrap_or_default(),
    }
}
