//! Publish-subscribe: each topic's data service and its event, the publisher that notifies
//! after each sample, the subscriber whose listener wakes its process, and the polled one.

use core::fmt::Debug;

use dynreg_messages::qos;
use dynreg_messages::service::Topic;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;

use super::holders::{holders_text, publisher_holders};
use super::{DataFactory, EventFactory, Payload, Ports, PortsError, Svc, service_name, with_retry};

impl Ports {
    pub(super) fn data_service<T: Payload>(
        &self,
        topic: Topic,
    ) -> Result<(String, DataFactory<T>), PortsError> {
        let name = self.instance.topic(topic);
        let sname = service_name(&name)?;
        let data = with_retry(|| {
            self.node
                .service_builder(&sname)
                .publish_subscribe::<T>()
                .max_publishers(qos::max_publishers(topic))
                .max_subscribers(qos::MAX_SUBSCRIBERS)
                .max_nodes(qos::MAX_NODES)
                .subscriber_max_buffer_size(qos::MAX_SUBSCRIBER_BUFFER)
                .history_size(qos::history_size(topic))
                .enable_safe_overflow(qos::SAFE_OVERFLOW)
                .open_or_create()
        })
        .map_err(|e| PortsError::Open {
            service: name.clone(),
            pattern: "publish-subscribe",
            detail: format!("{e:?}"),
        })?;
        Ok((name, data))
    }

    pub(super) fn pubsub<T: Payload>(
        &self,
        topic: Topic,
    ) -> Result<(String, DataFactory<T>, EventFactory), PortsError> {
        let (name, data) = self.data_service::<T>(topic)?;
        let sname = service_name(&name)?;
        let event = with_retry(|| {
            self.node
                .service_builder(&sname)
                .event()
                .max_notifiers(qos::MAX_NOTIFIERS)
                .max_listeners(qos::MAX_LISTENERS)
                .max_nodes(qos::MAX_NODES)
                .event_id_max_value(qos::EVENT_SAMPLE)
                .open_or_create()
        })
        .map_err(|e| PortsError::Open {
            service: name.clone(),
            pattern: "event",
            detail: format!("{e:?}"),
        })?;
        Ok((name, data, event))
    }

    /// A publisher on `topic` that notifies the topic's event after each sample.
    pub fn publisher<T: Payload>(&self, topic: Topic) -> Result<TopicPublisher<T>, PortsError> {
        let (name, data, event) = self.pubsub::<T>(topic)?;
        let publisher = data
            .publisher_builder()
            .max_loaned_samples(qos::MAX_LOANED_SAMPLES)
            // Never block: a slow or dead subscriber loses its oldest samples instead.
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| match e {
                PublisherCreateError::ExceedsMaxSupportedPublishers => PortsError::Taken {
                    service: name.clone(),
                    port: "publisher",
                    max: qos::max_publishers(topic),
                    holders: holders_text(&publisher_holders(&data)),
                },
                e => PortsError::Port {
                    service: name.clone(),
                    port: "publisher",
                    detail: format!("{e:?}"),
                },
            })?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| PortsError::Port {
                service: name.clone(),
                port: "notifier",
                detail: format!("{e:?}"),
            })?;
        Ok(TopicPublisher {
            name,
            publisher,
            notifier,
        })
    }

    /// A subscriber on `topic` with a buffer of `buffer` samples (at most
    /// [`qos::MAX_SUBSCRIBER_BUFFER`]) and a listener on the topic's event.
    pub fn subscriber<T: Payload>(
        &self,
        topic: Topic,
        buffer: usize,
    ) -> Result<TopicSubscriber<T>, PortsError> {
        let (name, data, event) = self.pubsub::<T>(topic)?;
        let subscriber = data
            .subscriber_builder()
            .buffer_size(buffer.clamp(1, qos::MAX_SUBSCRIBER_BUFFER))
            .create()
            .map_err(|e| PortsError::Port {
                service: name.clone(),
                port: "subscriber",
                detail: format!("{e:?}"),
            })?;
        let listener = event
            .listener_builder()
            .create()
            .map_err(|e| PortsError::Port {
                service: name.clone(),
                port: "listener",
                detail: format!("{e:?}"),
            })?;
        Ok(TopicSubscriber {
            name,
            subscriber,
            listener,
        })
    }

    /// A subscriber on `topic` without a listener: for an input a stage only reads when it
    /// wakes for another (registration reads the gate's commands so), so the topic's
    /// publisher does not notify one more listener per sample and the stage gets no extra
    /// wake-ups.
    pub fn polled_subscriber<T: Payload>(
        &self,
        topic: Topic,
        buffer: usize,
    ) -> Result<PolledSubscriber<T>, PortsError> {
        let (name, data) = self.data_service::<T>(topic)?;
        let subscriber = data
            .subscriber_builder()
            .buffer_size(buffer.clamp(1, qos::MAX_SUBSCRIBER_BUFFER))
            .create()
            .map_err(|e| PortsError::Port {
                service: name.clone(),
                port: "subscriber",
                detail: format!("{e:?}"),
            })?;
        Ok(PolledSubscriber { name, subscriber })
    }
}

/// A publisher that notifies its topic's event after each sample.
pub struct TopicPublisher<T: Payload> {
    name: String,
    publisher: Publisher<Svc, T, ()>,
    notifier: Notifier<Svc>,
}

impl<T: Payload> Debug for TopicPublisher<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("TopicPublisher")
            .field("service", &self.name)
            .finish()
    }
}

impl<T: Payload> TopicPublisher<T> {
    /// The service name.
    pub fn service(&self) -> &str {
        &self.name
    }

    /// Writes `value` into a loaned shared-memory sample, sends it and wakes the listeners.
    /// Returns how many subscribers received it.
    pub fn send(&self, value: T) -> Result<usize, PortsError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| self.send_error(format!("{e:?}")))?;
        let delivered = sample
            .write_payload(value)
            .send()
            .map_err(|e| self.send_error(format!("{e:?}")))?;
        self.notify()?;
        Ok(delivered)
    }

    pub(super) fn send_error(&self, detail: String) -> PortsError {
        PortsError::Send {
            service: self.name.clone(),
            detail,
        }
    }

    /// Wakes the topic's listeners (the futex: no system call when nobody sleeps).
    pub(super) fn notify(&self) -> Result<(), PortsError> {
        self.notifier
            .notify_with_custom_event_id(EventId::new(qos::EVENT_SAMPLE))
            .map(|_| ())
            .map_err(|e| self.send_error(format!("notify: {e:?}")))
    }

    /// Connects subscribers that joined since the last send and hands them the topic's
    /// history (see `qos::history_size`) now rather than with the next send. Without a new
    /// subscriber it reads one counter in shared memory: no system call.
    pub fn update_connections(&self) -> Result<(), PortsError> {
        self.publisher
            .update_connections()
            .map_err(|e| self.send_error(format!("connecting new subscribers: {e:?}")))
    }

    /// Builds the sample in the loaned shared memory: `fill` writes it there, starting from
    /// `T::default()` constructed in place, so nothing is assembled elsewhere and copied in.
    /// Sends it and wakes the listeners like [`TopicPublisher::send`].
    pub fn send_with(&self, fill: impl FnOnce(&mut T)) -> Result<usize, PortsError>
    where
        T: Default,
    {
        let mut sample = self
            .publisher
            .loan()
            .map_err(|e| self.send_error(format!("{e:?}")))?;
        fill(sample.payload_mut());
        let delivered = sample
            .send()
            .map_err(|e| self.send_error(format!("{e:?}")))?;
        self.notify()?;
        Ok(delivered)
    }
}

/// A subscriber with the listener of its topic's event.
pub struct TopicSubscriber<T: Payload> {
    name: String,
    subscriber: Subscriber<Svc, T, ()>,
    listener: Listener<Svc>,
}

impl<T: Payload> Debug for TopicSubscriber<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("TopicSubscriber")
            .field("service", &self.name)
            .finish()
    }
}

impl<T: Payload> TopicSubscriber<T> {
    /// The service name.
    pub fn service(&self) -> &str {
        &self.name
    }

    /// The listener to attach to a WaitSet (see [`crate::wake::Waker`]).
    pub fn listener(&self) -> &Listener<Svc> {
        &self.listener
    }

    /// Consumes pending event notifications, so the listener stops signalling readiness.
    pub fn clear_events(&self) {
        // A failed try_wait only means nothing was pending or the event is gone; the
        // samples themselves are read from the subscriber, so nothing is lost.
        let _ = self.listener.try_wait(|_| {});
    }

    /// The next buffered sample, copied out of shared memory.
    pub fn receive(&self) -> Result<Option<T>, PortsError> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => Ok(Some(*sample.payload())),
            Ok(None) => Ok(None),
            Err(e) => Err(PortsError::Receive {
                service: self.name.clone(),
                detail: format!("{e:?}"),
            }),
        }
    }

    /// Hands every buffered sample to `f`, in order, without copying it out of shared memory.
    /// Returns how many there were.
    pub fn drain(&self, f: impl FnMut(&T)) -> Result<usize, PortsError> {
        self.clear_events();
        drain_subscriber(&self.name, &self.subscriber, f)
    }
}

/// A subscriber read on the stage's own schedule (see [`Ports::polled_subscriber`]).
pub struct PolledSubscriber<T: Payload> {
    name: String,
    subscriber: Subscriber<Svc, T, ()>,
}

impl<T: Payload> Debug for PolledSubscriber<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("PolledSubscriber")
            .field("service", &self.name)
            .finish()
    }
}

impl<T: Payload> PolledSubscriber<T> {
    /// The service name.
    pub fn service(&self) -> &str {
        &self.name
    }

    /// Hands every buffered sample to `f`, in order. Returns how many there were.
    pub fn drain(&self, f: impl FnMut(&T)) -> Result<usize, PortsError> {
        drain_subscriber(&self.name, &self.subscriber, f)
    }
}

/// Hands every sample buffered in `subscriber` (of service `name`) to `f`, in place in shared
/// memory, in order; how many there were.
pub(super) fn drain_subscriber<T: Payload>(
    name: &str,
    subscriber: &Subscriber<Svc, T, ()>,
    mut f: impl FnMut(&T),
) -> Result<usize, PortsError> {
    let mut n = 0;
    loop {
        match subscriber.receive() {
            Ok(Some(sample)) => {
                f(sample.payload());
                n += 1;
            }
            Ok(None) => return Ok(n),
            Err(e) => {
                return Err(PortsError::Receive {
                    service: name.to_owned(),
                    detail: format!("{e:?}"),
                });
            }
        }
    }
}
