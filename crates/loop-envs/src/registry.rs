//! The task registry: ids with versions, as Gymnasium's `gymnasium.make`.

use crate::env::{Env, EnvError};
use crate::native;
use crate::wrappers::TimeLimit;

/// One registered task.
#[derive(Clone, Copy)]
pub struct Entry {
    pub id: &'static str,
    /// The episode length that [`make`] enforces with [`TimeLimit`].
    pub max_episode_steps: usize,
    /// Builds the task without wrappers.
    pub build: Builder,
    /// Whether steps carry a safety cost (training loops then log episode costs).
    pub cost: bool,
}

/// Builds a task without wrappers.
pub type Builder = fn() -> Result<Box<dyn Env>, EnvError>;

/// Registry entries from (id, episode length, builder) triples.
fn entries_of<const N: usize>(
    tasks: [(&'static str, usize, Builder); N],
    cost: bool,
) -> impl Iterator<Item = Entry> {
    tasks
        .into_iter()
        .map(move |(id, max_episode_steps, build)| Entry {
            id,
            max_episode_steps,
            build,
            cost,
        })
}

fn boxed<E: Env + Default + 'static>() -> Result<Box<dyn Env>, EnvError> {
    Ok(Box::new(E::default()))
}

/// Every registered task, in listing order.
pub fn entries() -> Vec<Entry> {
    #[allow(unused_mut)]
    let mut entries = vec![
        Entry {
            id: native::pendulum::ID,
            max_episode_steps: native::pendulum::MAX_EPISODE_STEPS,
            build: boxed::<native::Pendulum>,
            cost: false,
        },
        Entry {
            id: native::mountain_car::ID,
            max_episode_steps: native::mountain_car::MAX_EPISODE_STEPS,
            build: boxed::<native::MountainCarContinuous>,
            cost: false,
        },
    ];
    let drift: [(&'static str, usize, Builder); 2] = [
        (native::drift::ID, native::drift::MAX_EPISODE_STEPS, || {
            Ok(Box::new(native::Drift::new(
                native::DriftObservation::Relative,
            )))
        }),
        (
            native::drift::ID_LOOP,
            native::drift::MAX_EPISODE_STEPS,
            || {
                Ok(Box::new(native::Drift::new(
                    native::DriftObservation::State,
                )))
            },
        ),
    ];
    entries.extend(entries_of(drift, true));
    #[cfg(feature = "mujoco")]
    entries.extend(crate::mujoco::tasks().into_iter().map(|(id, build)| Entry {
        id,
        max_episode_steps: crate::mujoco::MAX_EPISODE_STEPS,
        build,
        cost: false,
    }));
    #[cfg(feature = "mujoco")]
    {
        entries.extend(entries_of(crate::mujoco::safety::tasks(), true));
        entries.extend(entries_of(crate::mujoco::adroit::tasks(), false));
        entries.extend(entries_of(crate::mujoco::dclaw::tasks(), false));
    }
    entries
}

/// Every registered id.
pub fn ids() -> Vec<&'static str> {
    entries().iter().map(|e| e.id).collect()
}

/// Looks up a task by id; an unknown id is an error listing the known ones.
pub fn entry(id: &str) -> Result<Entry, EnvError> {
    entries()
        .into_iter()
        .find(|e| e.id == id)
        .ok_or_else(|| EnvError::UnknownId {
            id: id.to_string(),
            known: ids().into_iter().map(String::from).collect(),
        })
}

/// Whether the registered task `id` has a safety cost (false for an unknown id).
pub fn has_cost(id: &str) -> bool {
    entry(id).is_ok_and(|e| e.cost)
}

/// The task without wrappers (no time limit).
pub fn make_raw(id: &str) -> Result<Box<dyn Env>, EnvError> {
    (entry(id)?.build)()
}

/// The task with its registered time limit, as `gymnasium.make(id)`.
pub fn make(id: &str) -> Result<Box<dyn Env>, EnvError> {
    let entry = entry(id)?;
    Ok(Box::new(TimeLimit::new(
        (entry.build)()?,
        entry.max_episode_steps,
    )))
}
